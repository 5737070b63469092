"""Scenes: structures with analytic M, D, K and MuJoCo models that carry the same physics."""
