backend: csv          # torchrl CSVLogger under <run_dir>/logs
