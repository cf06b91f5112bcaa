"""Offscreen rendering of the scene (GGUI)."""
