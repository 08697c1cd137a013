"""Circulation bases of the potential jump: `base.py` (interface), one file per basis."""
