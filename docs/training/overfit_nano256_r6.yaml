# Run 6: run 5 at input 256x192 (0.8 x the 320x240 images, no letterbox padding) instead of 160x128: the
# residual error of run 5 is depth (4.8 mm mean), read from box size that is 7-15 px at 160x128.
# Run 5 was: run 4 (overfit_nano160_r4.yaml) with the depth term in log depth (loss.depth_space: log) and a
# straight-through bound on the depth output: in run 4, 14 of 110 targets had detections with tz ~ 0 (the
# depth output stuck below the decoder's hard clamp, where neither ADD nor |dz| gave it a gradient).
# Run 4 was: overfit_nano160_lr01.yaml with a wider centre OKS falloff
# (loss.oks_sigma 0.05: 4 sigma^2 w h = 0.01 w h, a 1/e radius of 10 % of the box side instead of the
# reference's 5.2 %, which is under a pixel for a 15 px box at 160x128) and twice the learning rate
# (0.02 at batch 4) with a gradient-norm guard (grad_clip 150, logged in loss_curve.csv's grad_norm).
# One scene of the held-out data (25 images), nano 160x128, no augmentation, 2,500 steps of batch 4, no EMA.
model: nano
input_size: [256, 192]
epochs: 417
max_steps: 2500
batch_size: 4
base_lr: 0.32            # per 64 images -> 0.02 at batch 4
warmup_epochs: 20
ema: false
num_workers: 0
threads: 1
grad_clip: 150
augment: {enabled: false}
loss: {oks_sigma: 0.05, depth_space: log}
