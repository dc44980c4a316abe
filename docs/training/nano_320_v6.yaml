# The 1,000-image CPU budget run, fourth try: v5 (one class, the old run's loss weights and learning rate)
# with the old trainer's rotation target, turned about the axis for every berry (only the axis supervised),
# for the first 10 of the 20 epochs, then the per-object target of issue 12 (full rotation for the
# berries not declared symmetric). In v3-v5 the rot6d and axis terms hardly moved in 1,240 steps; the old
# run, axis-only for all 20 epochs, reached 55.9 deg axis error.
model: nano
input_size: [320, 256]
epochs: 20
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
axis_only_epochs: 10
augment: {enabled: true, rotation_deg: 10, translation: 0.1, scale: [0.9, 1.1], hsv: [0.015, 0.5, 0.35]}
loss: {oks: 1.0, oks_sigma: 0.0707, rot_reduction: mean, depth_norm: z, depth_space: log}
classes: single
