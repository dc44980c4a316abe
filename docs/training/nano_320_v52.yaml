# Budget run v52 (nineteenth session): v50 with 42 of 50 epochs at 224x160. v50: v48 (v46's recipe, seed 0) with the data loaded in the main process
# (num_workers 0: faster on two cores, benchmarks/train_step_bench.py --workers) and 4 more epochs at 224x160.
model: nano
input_size: [320, 256]
early_input_size: [224, 160]
early_epochs: 42
epochs: 50
batch_size: 16
base_lr: 0.016           # per 64 images -> 0.004 at batch 16
warmup_epochs: 0.5
min_lr_ratio: 0.05
ema: true
min_visib: 0.1
num_workers: 0
threads: 2
channels_last: true
cache_images: true
val_every: 0
grad_clip: 150
augment: {enabled: true, rotation_deg: 10, translation: 0.1, scale: [0.9, 1.1], hsv: [0.015, 0.5, 0.35]}
loss: {oks: 1.0, oks_sigma: 0.0707, rot_reduction: mean, depth_norm: diameter, depth_space: log, axis: 3.0, rot: 3.0}
classes: single
optimizer: adamw
no_aug_epochs: 3
bn_eps: 1.0e-5
bn_momentum: 0.1
seed: 0
