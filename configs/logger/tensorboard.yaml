backend: tensorboard  # torchrl TensorboardLogger under <run_dir>/logs (pip install acvg-rl[tensorboard])
