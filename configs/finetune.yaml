# Fine-tuning on expert (teleoperation) data, the paper's recipe: lr 5e-5, batch 16. The model and encoder are
# those of the starting checkpoint, so this file has no model or encoder section:
#   citywalker finetune configs/finetune.yaml --from runs/citywalker_2000h/last.ckpt "data.datasets=[/data/teleop]"
output_dir: runs/finetune
data: {datasets: [datasets/teleop], batch_size: 16, num_workers: 4}
loss: {waypoint: 1.0, orientation: 5.0, arrival: 1.0, feature: 0.1}
optim: {lr: 5.0e-5, weight_decay: 0.01, schedule: cosine, warmup_steps: 0}
trainer: {max_epochs: 10, accelerator: auto, devices: 1, precision: auto, seed: 0, logger: tensorboard}
