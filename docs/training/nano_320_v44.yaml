# Budget run v44 (thirteenth session): v40 with 10 full-size epochs instead of 8 (20 + 10 = 30 epochs,
# 20*62*0.447 + 10*62*0.734 = 1,009 s at v40's step times). v40: v38 (v20's recipe, channels_last, two threads) with progressive resizing:
# the first 24 of 32 epochs at 224x160 (0.44x the pixels; 0.474 s per step against 0.678 at 320x256 in one
# benchmarks/train_step_bench.py run each on this machine), the last 8 at 320x256 (the last 3 unaugmented), so
# that 32 epochs fit the old run's 1,133 s (24*62*0.474 + 8*62*0.678 = 1,041 s) where v38 fitted 24.
model: nano
input_size: [320, 256]
early_input_size: [224, 160]
early_epochs: 20
epochs: 30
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
no_aug_epochs: 3
bn_eps: 1.0e-5
bn_momentum: 0.1
