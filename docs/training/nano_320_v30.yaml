# Budget run v30: v29 with seed 1.
# Budget run v20: v18 with the axis and rot6d terms 3x (loss.axis: 3, loss.rot: 3).
# Budget run v18: the three changes that each helped on their own, together: v11's BatchNorm (PyTorch defaults,
# eps 1e-5, momentum 0.1), v12's depth error in diameters, v13/v14's last 3 epochs unaugmented.
model: nano
input_size: [320, 256]
epochs: 20
batch_size: 16
base_lr: 0.016           # per 64 images -> 0.004 at batch 16
warmup_epochs: 0.5
min_lr_ratio: 0.05
ema: true
min_visib: 0.1
num_workers: 1
threads: 1
val_every: 5
grad_clip: 150
augment: {enabled: true, rotation_deg: 10, translation: 0.1, scale: [0.9, 1.1], hsv: [0.015, 0.5, 0.35]}
loss: {oks: 1.0, oks_sigma: 0.0707, rot_reduction: mean, depth_norm: diameter, depth_space: log, axis: 3.0, rot: 3.0}
classes: single
optimizer: adamw
no_aug_epochs: 3
bn_eps: 1.0e-5
bn_momentum: 0.1
ema_decay: 0.995
ema_tau: 100
seed: 1
