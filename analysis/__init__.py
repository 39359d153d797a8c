"""The runnable studies (``python analysis/NAME.py`` in the repository), shipped as
``edubal_drake.studies``: ``python -m edubal_drake.studies.NAME --out DIR`` from an installed
package. NAME: paper_figures, servo_step, run_scenarios, screenshot_recording,
region_of_attraction, backlash_limit_cycles."""
