"""Training and evaluation of DexPour policies (stable-baselines3 PPO, behaviour cloning, ablations)."""
