# build_world_model("mcnet", image_size, action_dim, **kwargs) (acvg_rl/models/registry.py): MCNet as its public
# code builds it (acvg_rl/models/mcnet.py). It reads gf = widths[0] (default 64, the code's) and convlstm_channels
# (default 4gf); the other generator kwargs a preset sets do not apply to it (docs/baselines.md).
name: mcnet
kwargs: {}
