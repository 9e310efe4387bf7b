# build_world_model("acvg", image_size, action_dim, **kwargs) (acvg_rl/models/registry.py)
name: acvg
kwargs: {}
