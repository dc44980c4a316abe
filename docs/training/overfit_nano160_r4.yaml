# Run 4 of the issue-12 overfit experiment: overfit_nano160_lr01.yaml with a wider centre OKS falloff
# (loss.oks_sigma 0.05: 4 sigma^2 w h = 0.01 w h, a 1/e radius of 10 % of the box side instead of the
# reference's 5.2 %, which is under a pixel for a 15 px box at 160x128) and twice the learning rate
# (0.02 at batch 4) with a gradient-norm guard (grad_clip 150, logged in loss_curve.csv's grad_norm).
# One scene of the held-out data (25 images), nano 160x128, no augmentation, 2,500 steps of batch 4, no EMA.
model: nano
input_size: [160, 128]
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
loss: {oks_sigma: 0.05}
