# Run 10: run 8 (overfit_nano256_r8.yaml) with the depth error relative to depth (loss.depth_norm: z, the
# old trainer's |dz| / z) instead of diameters. In run 9 the ADD and depth terms sat near 2 for some 3,000
# steps and fell only as the learning rate decayed (run 8: ADD 0.63 d at step 2,000, 0.10 d at the end):
# an L1 term's gradient keeps its size near
# the optimum, and in diameters the gradient on the head's ln tz output is tz / d at any error size (6 on
# average over these targets, 2 to 11), against 1 for the error relative to depth. Everything else
# as run 8 (25 images of scene 40, nano 256x192, no augmentation, batch 4, no EMA, lr 0.02, grad_clip 150,
# oks_sigma 0.05, log depth, 5,000 steps).
model: nano
input_size: [256, 192]
epochs: 834
max_steps: 5000
batch_size: 4
base_lr: 0.32            # per 64 images -> 0.02 at batch 4
warmup_epochs: 20
ema: false
num_workers: 0
threads: 1
grad_clip: 150
augment: {enabled: false}
loss: {oks_sigma: 0.05, depth_space: log, depth_norm: z}
