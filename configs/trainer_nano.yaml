# YOLOX-6D-Pose-style trainer, model size "nano". Loss weights: 1 for the pose terms, as in the paper.
model: nano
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
# loss scales of the reference (edgeai-yolox yolo_object_pose_head.py): rot6d L1 summed, centre OKS weight 5
# with sigma 0.026, depth error in diameters; symmetry-aware rot target only for objects declared symmetric
loss: {obj: 1.0, cls: 1.0, iou: 5.0, add: 1.0, rot: 1.0, axis: 1.0, oks: 5.0, oks_sigma: 0.026, ard: 1.0,
       rot_reduction: sum, depth_norm: diameter, symmetric_rot: true}
grad_clip: 0            # the reference does not clip
bn_eps: 0.001           # YOLOX BatchNorm
bn_momentum: 0.03
allocentric: false
amp: true               # CUDA only
val_every: 0            # N > 0 with --val-dataset: validate every N epochs, best.pt by ADD-S@0.1d
