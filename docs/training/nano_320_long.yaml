# The longer CPU run of issue 12: nano_320_v3.yaml (the 1,000-image budget run's recipe, same data and
# held-out validation scenes) for 60 epochs instead of 20 (3,750 steps of batch 16, about two hours on one
# core of this 2-core machine beside the other runs); the cosine schedule is stretched to match.
model: nano
input_size: [320, 256]
epochs: 60
batch_size: 16
base_lr: 0.16            # per 64 images -> 0.04 at batch 16
warmup_epochs: 1
min_lr_ratio: 0.05
ema: true
min_visib: 0.1
num_workers: 1
threads: 1
val_every: 5
grad_clip: 150
augment: {enabled: true, rotation_deg: 10, translation: 0.1, scale: [0.9, 1.1], hsv: [0.015, 0.5, 0.35]}
loss: {oks_sigma: 0.05, depth_space: log}
