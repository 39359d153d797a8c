"""Visualization: headless Meshcat recordings (standalone HTML) and time-series plots."""
