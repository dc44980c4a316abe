# The 1,000-image CPU budget run, second try: nano_320_v3.yaml with one class ("strawberry" of any variant,
# classes: single) instead of one class per obj_id. v3 learned pose as well as the old run in its training
# loss, but on held-out images its per-variant class scores stayed below the 0.25 threshold (detection
# recall 0.02 on its own training scenes; 0.21 at --conf 0.02), since six similar berry shapes are hard to
# tell apart at 20-40 px; the old trainer, whose table this run is compared with, had one class too.
model: nano
input_size: [320, 256]
epochs: 20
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
