"""The linear models of the loop: :mod:`.as_run` (the firmware as it runs, lifted to its frame;
the ideal model of the paper's plant with a linear law) and :mod:`.nonlinear` (the paper's
nonlinear Eqs. 3-4 in closed form)."""
