"""twist_lmo: CPU-first training, export and sim2sim of a WholeBodyVLA-style LMO humanoid controller."""

__version__ = "0.1.0"
