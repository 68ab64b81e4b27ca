"""Thin views of the task for the ecosystem: PettingZoo (``parallel``; the versioned module is
``escort_env.escort_v0``), stable-baselines3 (``vector``), TorchRL (``torchrl``) and
BenchMARL (``benchmarl``), and how a scene is drawn (``render``: the fronts' ``render()`` and
the tools' figures). No physics, control, reward or metric is computed here."""
