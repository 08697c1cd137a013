"""Fluid models: one family behind `AbstractFluid` (base.py), one file per model."""
