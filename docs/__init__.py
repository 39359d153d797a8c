"""The documentation (Markdown and its figures), shipped as package data ``edubal_drake.docs``."""
