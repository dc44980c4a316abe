# The documented CPU training run (docs/training/): nano model, 320x256 input, 1,000 images of
# configs/train_320.yaml. A short schedule for a 2-core CPU: the learning rate is raised to 0.01 at
# batch 16 (base_lr per 64 images = 0.04) because only a few epochs fit in the session.
model: nano
input_size: [320, 256]
epochs: 20
seed: 1
threads: 2
batch_size: 16
base_lr: 0.04
warmup_epochs: 0.5
min_lr_ratio: 0.05
ema: true
min_visib: 0.1
num_workers: 1
augment: {enabled: true, rotation_deg: 10, translation: 0.1, scale: [0.9, 1.1], hsv: [0.015, 0.5, 0.35]}
loss: {obj: 1.0, cls: 1.0, iou: 5.0, add: 1.0, rot: 1.0, oks: 1.0, ard: 1.0, symmetric_rot: true}
