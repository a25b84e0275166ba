"""Training and evaluation entry points for stable-baselines3 agents (outside the library)."""
