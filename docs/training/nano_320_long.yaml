# The longer CPU run of issue 12: nano_320_v4.yaml (the 1,000-image budget run's recipe: one class, the
# reference loss scales with oks_sigma 0.05 and the log-depth term; same data and held-out validation
# scenes) for 30 epochs instead of 20 (1,860 steps of batch 16: what fits the rest of the session on one core
# of this 2-core machine beside the other runs); the cosine schedule is stretched to match.
model: nano
input_size: [320, 256]
epochs: 30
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
classes: single
