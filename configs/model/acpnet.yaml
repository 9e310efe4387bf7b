# build_world_model("acpnet", image_size, action_dim, **kwargs) (acvg_rl/models/registry.py)
name: acpnet
kwargs: {}
