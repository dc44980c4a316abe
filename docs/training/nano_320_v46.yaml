# Budget run v46 (fourteenth session): v45 with 34 of 42 epochs at 224x160 and cache_images (the images decoded
# once; the same batches, tested). Budget of the day 1,039 s (see nano_320_v45.yaml); v45's steps in its run:
# 0.321 s at 224x160, 0.544 at 320x256 -> 34*62*0.321 + 8*62*0.544 = 947 s before the cache's saving.
model: nano
input_size: [320, 256]
early_input_size: [224, 160]
early_epochs: 34
epochs: 42
batch_size: 16
base_lr: 0.016           # per 64 images -> 0.004 at batch 16
warmup_epochs: 0.5
min_lr_ratio: 0.05
ema: true
min_visib: 0.1
num_workers: 1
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
