"""lftools: per-object light fields of dynamic scenes (Li, Ke, Huang, Zheng), baked,
compressed and rendered."""

__version__ = "0.1.0"
