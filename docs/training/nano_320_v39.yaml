# Budget run v39: v38 with seed 1 (initial weights, augmentation, batch order).
# Budget run v38 (twelfth session): v20's recipe in the old table's wall-time budget rather than its epoch
# count. The old run's 20 epochs took 1,133 s on this machine (its step, 0.905 s, is the same today:
# benchmarks/train_step_bench.py beside the old trainer); with channels_last, two threads alone on the machine and
# the cheaper colour jitter this trainer's step is ~0.75 s, so 24 epochs (1,488 steps) fit the same time.
# Everything else as v20: v18 with the axis and rot6d terms 3x; v18: PyTorch BatchNorm defaults, depth in
# diameters (log), the last 3 epochs unaugmented; AdamW 0.004 at batch 16.
model: nano
input_size: [320, 256]
epochs: 24
batch_size: 16
base_lr: 0.016           # per 64 images -> 0.004 at batch 16
warmup_epochs: 0.5
min_lr_ratio: 0.05
ema: true
min_visib: 0.1
num_workers: 1
threads: 2
channels_last: true
val_every: 0
grad_clip: 150
augment: {enabled: true, rotation_deg: 10, translation: 0.1, scale: [0.9, 1.1], hsv: [0.015, 0.5, 0.35]}
loss: {oks: 1.0, oks_sigma: 0.0707, rot_reduction: mean, depth_norm: diameter, depth_space: log, axis: 3.0, rot: 3.0}
classes: single
optimizer: adamw
seed: 1
no_aug_epochs: 3
bn_eps: 1.0e-5
bn_momentum: 0.1
