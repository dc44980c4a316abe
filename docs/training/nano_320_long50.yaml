# The longer CPU run of issue 12 (fourth session): budget run v5's recipe (nano_320_v5.yaml: one class, the
# old run's loss weights and lr 0.01 at batch 16, per-object rotation target, axis term, log depth), the
# best of v3-v6 at 20 epochs, for 50 epochs (3,100 steps of batch 16; what fits this session on one core
# beside the other runs), the cosine schedule stretched to match. Same data and held-out validation scenes.
model: nano
input_size: [320, 256]
epochs: 50
batch_size: 16
base_lr: 0.04            # per 64 images -> 0.01 at batch 16, as the old run
warmup_epochs: 0.5
min_lr_ratio: 0.05
ema: true
min_visib: 0.1
num_workers: 1
threads: 1
val_every: 5
grad_clip: 150
augment: {enabled: true, rotation_deg: 10, translation: 0.1, scale: [0.9, 1.1], hsv: [0.015, 0.5, 0.35]}
loss: {oks: 1.0, oks_sigma: 0.0707, rot_reduction: mean, depth_norm: z, depth_space: log}
classes: single
