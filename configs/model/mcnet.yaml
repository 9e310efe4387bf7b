# build_world_model("mcnet", image_size, action_dim, **kwargs) (acvg_rl/models/registry.py)
name: mcnet
kwargs: {}
