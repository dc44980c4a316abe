# Budget run v47 (fifteenth session): v45 with seed 1.
# Budget run v45 (fourteenth session): v40 with 30 of 38 epochs at 224x160 (v40: 24 of 32). The budget is the
# old run's 1,133 s scaled by the old trainer's step on the day (fourteenth session: 0.838 s per step against the
# old run's 0.914, steps 10-79 of 80, alone -> 1,039 s); train_step_bench the same day: 0.33-0.37 s per step at
# 224x160, 0.59-0.63 at 320x256 -> 30*62*0.35 + 8*62*0.61 = 954 s.
model: nano
input_size: [320, 256]
early_input_size: [224, 160]
early_epochs: 30
epochs: 38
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
seed: 1
