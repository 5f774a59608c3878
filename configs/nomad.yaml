# NoMaD (the reference's nomad.yaml model: context 3, 8 waypoints, 256-wide encoder, 4 layers × 4 heads, U-Net
# 64/128/256, 10 DDPM steps, goal masked half the time, 96×96 images) on goal images of our datasets: goals 0–20
# label steps ahead, actions trained for goals 3–20.
#   citywalker features DATASET --encoder pixels --set width=96 --set height=96
#   citywalker train configs/nomad.yaml "data.datasets=[DATASET]"
output_dir: runs/nomad
family: nomad
network: {context_size: 3, len_traj_pred: 8, encoding_size: 256, mha_num_attention_heads: 4, mha_num_attention_layers: 4, mha_ff_dim_factor: 4, down_dims: [64, 128, 256], num_diffusion_iters: 10, image_size: [96, 96]}
goal_samples: {distance_steps: [0, 20], action_steps: [3, 20]}
data: {datasets: [datasets/mine], inputs: features, batch_size: 32, num_workers: 0, samples: {stride: 2}}
optim: {lr: 1.0e-4, weight_decay: 0.01, schedule: cosine, warmup_steps: 100}
trainer: {max_epochs: 10, accelerator: cpu, devices: 1, precision: "32", logger: tensorboard}
