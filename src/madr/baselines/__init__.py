"""Baselines users compare MADR against: ISAACS (adversarial soft actor-critic)."""
