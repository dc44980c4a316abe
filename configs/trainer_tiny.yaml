# YOLOX-6D-Pose-style trainer, model size "tiny". Loss weights: 1 for the pose terms, as in the paper.
model: tiny
input_size: [320, 256]   # W, H (multiples of 32); 640x480 data is letterboxed to it
epochs: 30
batch_size: 16
base_lr: 0.01            # per 64 images (scaled with the batch, as YOLOX)
momentum: 0.9
weight_decay: 0.0005
warmup_epochs: 1
min_lr_ratio: 0.05
ema: true
min_visib: 0.1
num_workers: 2
augment:
  enabled: true
  rotation_deg: 10        # in-plane, about the principal point (R updated about the optical axis)
  translation: 0.10
  scale: [0.9, 1.1]       # tz divided by the scale
  hsv: [0.015, 0.5, 0.35]
loss: {obj: 1.0, cls: 1.0, iou: 5.0, add: 1.0, rot: 1.0, oks: 1.0, ard: 1.0, symmetric_rot: true}
