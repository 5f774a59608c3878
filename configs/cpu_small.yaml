# A small model that trains on one CPU in minutes from cached EfficientNet-Lite0 features (1280-d, projected to
# the 256-wide transformer and back for the feature loss):
#   citywalker features DATASET --encoder efficientnet-lite0 && citywalker train configs/cpu_small.yaml "data.datasets=[DATASET]"
output_dir: runs/cpu_small
model: {width: 256, depth: 4, heads: 4, ff_dim: 1024, dropout: 0.1}
encoder: {name: efficientnet-lite0, options: {}}
data: {datasets: [datasets/mine], batch_size: 32, num_workers: 0}
optim: {lr: 2.0e-4, weight_decay: 0.01, schedule: cosine}
trainer: {max_epochs: 10, accelerator: cpu, devices: 1, precision: "32", logger: tensorboard}
