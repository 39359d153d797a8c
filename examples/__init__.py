"""Example specs, controllers and scenarios, shipped as package data ``edubal_drake.examples``
(``edubal examples DIR`` copies them out)."""
