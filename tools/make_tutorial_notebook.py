"""Write examples/notebooks/student_controller.ipynb (cells without outputs).

    python tools/make_tutorial_notebook.py

The notebook is committed; edit its cells here and run this again (tests/test_notebook.py
executes it with nbclient).
"""
from pathlib import Path

import nbformat as nbf

cells = []


def md(text: str) -> None:
    cells.append(nbf.v4.new_markdown_cell(text.strip()))


def code(text: str) -> None:
    cells.append(nbf.v4.new_code_cell(text.strip()))



md("""
# A student's controller, from design to verdict

This notebook takes one controller the way a course would: design it on the paper's model,
read its margins on **both** models (the paper's ideal one and the loop as the firmware runs
it), check its robustness over uncertain parameters, run a scenario of the full nonlinear
robot, and make a plot and a video for the report. Every number comes from `edubal_drake`;
nothing here is specific to this controller, so change the weights and run it again.

Run it with `jupyter lab` in a folder made by `edubal examples DIR` (or anywhere: it writes
its files to `notebook_out/`).
""")
code("""
from pathlib import Path

import matplotlib
matplotlib.use("Agg")  # files, not windows; drop this line in Jupyter to see figures inline
import matplotlib.pyplot as plt
import numpy as np

from edubal_drake.params import Params
from edubal_drake.controllers import load_controller, design_controller

OUT = Path("notebook_out")
OUT.mkdir(exist_ok=True)
params = Params()  # the paper's robot (Table 1)
""")
md("""
## 1. Design

An LQR with our own weights on the paper's linear model, `y = (phi, phi_dot, theta,
theta_dot)`, designed for the 200 Hz controller with its one-sample compute delay
(`design: dlqr` is the default: a discrete LQR on the delay-augmented model). The same YAML
would go into a controller file for `edubal simulate --controller` or a spec.
""")
code("""
config = load_controller(text='''
controller:
  type: lqr4
  Q: [1.0, 1.0, 100.0, 1.0]     # diagonal weights on phi, phi_dot, theta, theta_dot
  R: [200.0]
  rate_hz: 200
  delay_samples: 1
''')
controller = design_controller(config, params)
print("state feedback u = -K (y, delayed u):", np.round(controller.state_feedback, 3))
print(f"every {controller.period * 1e3:.0f} ms, {controller.delay_samples} sample of compute delay")
""")
md("""
## 2. Margins on both models

*Ideal*: the paper's first-order servo and exact states, sampled at the controller rate with
its delay. *As-run*: the lifted linear model of the firmware as it runs (motors, IMU filter,
estimators, 1 kHz PI loops, the controller and its delay). Each row breaks the loop at one
point. The paper's LQR keeps far less margin as-run than its model promises; see how this
design does.
""")
code("""
from edubal_drake.analysis.margins import analyse_controller_margins

reports = analyse_controller_margins(params, controller)
print(f"{'model':7} {'point':18} {'GM up [dB]':>10} {'GM low [dB]':>11} {'PM [deg]':>9} {'disk':>6}")
for model, report in reports.items():
    for loop in report.to_dict()["loops"]:
        fmt = lambda v, p: "inf" if v is None else format(v, p)
        print(f"{model:7} {loop['loop']:18} {fmt(loop['gain_margin_upper_db'], '10.2f')} "
              f"{fmt(loop['gain_margin_lower_db'], '11.2f')} {fmt(loop['phase_margin_deg'], '9.1f')} "
              f"{fmt(loop['disk_margin'], '6.3f')}")
""")
md("""
## 3. Robustness: Monte Carlo over uncertain parameters

The ideal loop with the controller's law and delay, on 2,000 robots drawn uniformly from a box
of the COM height `l` and the servo time constant `t_em`; the 95 % interval is Wilson's.
""")
code("""
from edubal_drake.analysis.robust.sampled import Uncertain, monte_carlo

box = [Uncertain("robot.l", 0.075, 0.095), Uncertain("servo.t_em", 0.085, 0.115)]
mc = monte_carlo(params, box, controller, n=2000, seed=0)
low, high = mc.confidence_interval()
print(f"stable in {mc.stability_probability:.4f} of {mc.n} samples (95 % [{low:.4f}, {high:.4f}])")
""")
md("""
## 4. The full nonlinear robot: a scenario

The `push` scenario (a 4 N push for 0.1 s while balancing) on the robot as it really runs:
DC motors with back-EMF, backlash, quantized encoders, a noisy IMU, the tilt filter, 1 kHz PI
loops, this controller at 200 Hz and the safety supervisor. The scenario's criteria judge it.
""")
code("""
from edubal_drake.scenarios import run_scenario

run = run_scenario("push", params, controller)
for check in run.checks:
    print("pass" if check.passed else "FAIL", "|", check.name, "|", check.detail)
print("PASS" if run.passed else "FAIL")
""")
md("""
## 5. Figures and a video for the report

A plot of the run with units (`tilt` in degrees, wheel speed, voltage), and an animation of
the robot beside two signals with a moving time cursor (`.gif` with Pillow; `.mp4` needs
ffmpeg).
""")
code("""
from edubal_drake.viz.plots import plot_run
from edubal_drake.viz.video import render_video

t = run.result.time
tilt_deg = np.degrees(run.result.get("theta") - run.params.robot.equilibrium_tilt)
fig, ax = plt.subplots(figsize=(7, 3))
ax.plot(t, tilt_deg)
ax.set_xlabel("time [s]")
ax.set_ylabel("tilt from upright [deg]")
ax.set_title("push: tilt of the body")
ax.grid(True)
fig.tight_layout()
fig.savefig(OUT / "push_tilt.png", dpi=120)
plot_run(run.result, run.params, "push (all signals)", OUT / "push_signals.png")
render_video(run.result, run.params, OUT / "push.gif", ["theta", "voltage_left"], fps=10)
print(sorted(p.name for p in OUT.iterdir()))
""")
md("""
## Next

* `edubal verify` turns the same controller into a CI verdict: write a spec with its
  requirements (`specs/` of `edubal examples`), and it checks margins on both models at every
  loop-breaking point, robustness, a certified region of attraction and scenarios.
* Write your own scenario file (`docs/scenarios.md`) and give it to `run_scenario` or
  `edubal simulate --scenario`.
""")


def notebook():
    """The notebook (cell ids numbered, so that the file is reproducible)."""
    for i, cell in enumerate(cells):
        cell["id"] = f"cell-{i}"
    return nbf.v4.new_notebook(cells=cells, metadata={
        "kernelspec": {"name": "python3", "display_name": "Python 3", "language": "python"},
        "language_info": {"name": "python"}})


PATH = Path(__file__).resolve().parents[1] / "examples" / "notebooks" / "student_controller.ipynb"

if __name__ == "__main__":
    nbf.write(notebook(), PATH)
    print(f"wrote {PATH}")
