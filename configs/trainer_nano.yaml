# The nano model on ~1,000 images at 320x256 on a CPU: the recipe with the best held-out figures of
# docs/training.md (50 epochs: ADD-S@0.1d 0.288, @0.5d 0.771, translation 17.6 mm over matched berries, about
# 2 h on 2 cores). Every key not set here is the trainer's default (trainer/config.py).
model: nano
input_size: [320, 256]   # W, H (multiples of 32); 320x240 data is letterboxed to it
epochs: 50
batch_size: 16
optimizer: adamw         # at this budget AdamW fits rotation and depth better than SGD
base_lr: 0.016           # per 64 images: 0.004 at batch 16
warmup_epochs: 0.5
classes: single          # one "strawberry" class: one class per variant detected 3 % of held-out berries
augment:
  enabled: true
  rotation_deg: 10        # in-plane, about the principal point (R turned about the optical axis)
  translation: 0.10
  scale: [0.9, 1.1]       # tz divided by the scale
  hsv: [0.015, 0.5, 0.35]
# the old trainer's centre and rot6d scales beat the reference's at this budget; depth relative to z, log depth;
# no centre L1 (the default's, measured on the 20-image overfit, not yet on this budget: the figures above are
# without it)
loss: {oks: 1.0, oks_sigma: 0.0707, rot_reduction: mean, depth_norm: z, depth_space: log, centre: 0.0}
num_workers: 0           # on 2 cores the main process reads faster than one worker beside the training
cache_images: true
channels_last: true      # 1.2-1.4x faster convolutions on CPU; the same computation
val_every: 0             # N > 0 with --val-dataset: validate every N epochs, best.pt by ADD-S@0.1d
