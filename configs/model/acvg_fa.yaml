# build_world_model("acvg_fa", image_size, action_dim, **kwargs) (acvg_rl/models/registry.py)
name: acvg_fa
kwargs: {}
