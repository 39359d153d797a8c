"""``python``: a student's own Drake LeafSystem as the law.

``class: file.py:ClassName`` names a file relative to the controller's YAML
file (or spec) and a class in it; the firmware builds ``ClassName(period,
options)`` with the YAML mapping ``options``. Its ports:

* input ``y`` [4]: (phi, phi_dot, theta, theta_dot) minus the reference state
  (:data:`edubal_drake.systems.controllers.Y_NAMES`);
* input ``command`` [4] (optional): (theta_ref, position_ref, velocity_ref, yaw_rate);
* input ``enable`` [1] (optional): 1 while the supervisor lets the robot drive;
* output ``wheel_speed_ref`` [1]: u [rad/s].

State, if any, must be discrete and updated by one periodic discrete update at
``period`` (``DeclarePeriodicDiscreteUpdateEvent``); an output may feed
through ``y`` (Drake evaluates it at the sample with the state before the
update, the usual x[k], y[k] -> u[k]). The analyses use the system's
linearization at rest (``y = 0``): Drake's ``Linearize`` when the system
converts to AutoDiff (e.g. a ``TemplateSystem``), otherwise central finite
differences of its discrete update and output
(:func:`edubal_drake.controllers.linearization.linearize_law`).
"""

import dataclasses as dc
import importlib.util
import sys
import typing
from pathlib import Path

from ..params import Params, ParamsError
from .base import ControllerBase, DesignedController, register

__all__ = ["PythonController", "load_law_class"]


def load_law_class(spec: str, base_dir: str):
    """The class named by ``file.py:ClassName`` (file relative to ``base_dir``)."""
    where = "controller.class"
    if not isinstance(spec, str) or spec.count(":") != 1:
        raise ParamsError(f"{where}: got {spec!r}, use file.py:ClassName")
    file, name = spec.split(":")
    if not file.endswith(".py") or not name.isidentifier():
        raise ParamsError(f"{where}: got {spec!r}, use file.py:ClassName (a .py file, a class name)")
    path = (Path(base_dir or ".") / file).resolve()
    if not path.is_file():
        raise ParamsError(f"{where}: no file {path}; the path is relative to the YAML file")
    module_name = f"edubal_user_controller_{abs(hash(str(path)))}"
    try:
        module = sys.modules.get(module_name)
        if module is None:
            loader_spec = importlib.util.spec_from_file_location(module_name, path)
            module = importlib.util.module_from_spec(loader_spec)
            loader_spec.loader.exec_module(module)
            sys.modules[module_name] = module
    except Exception as err:  # the user's file: any error is bad input, named in one line
        raise ParamsError(f"{where}: importing {path.name} failed: "
                          f"{err.__class__.__name__}: {err}") from None
    cls = getattr(module, name, None)
    if cls is None:
        raise ParamsError(f"{where}: {path.name} has no class {name!r}")
    return cls


def check_law_ports(system, where: str = "controller.class") -> None:
    """The law has the documented ports (ParamsError otherwise)."""
    def size(kind, port_name):
        has = system.HasInputPort if kind == "input" else system.HasOutputPort
        if not has(port_name):
            return None
        get = system.GetInputPort if kind == "input" else system.GetOutputPort
        return get(port_name).size()

    if size("input", "y") != 4:
        raise ParamsError(f"{where}: the system needs an input port 'y' of size 4")
    if size("output", "wheel_speed_ref") != 1:
        raise ParamsError(f"{where}: the system needs an output port 'wheel_speed_ref' of size 1")
    for name, n in (("command", 4), ("enable", 1)):
        got = size("input", name)
        if got is not None and got != n:
            raise ParamsError(f"{where}: input port {name!r} must have size {n}, got {got}")
    if system.num_continuous_states():
        raise ParamsError(f"{where}: the law must be discrete (it has continuous states)")


@register("python")
@dc.dataclass
class PythonController(ControllerBase):
    """A user LeafSystem (see the module docstring).

    Attributes
    ----------
    law_class : str
        ``file.py:ClassName`` (YAML key ``class``).
    options : mapping
        Passed to the constructor.
    """

    #: YAML key -> field (``class`` is a Python keyword).
    YAML_ALIASES: typing.ClassVar[dict] = {"class": "law_class"}

    type: str = "python"
    law_class: str = ""
    options: typing.Dict[str, typing.Any] = dc.field(default_factory=dict)
    base_dir: str = dc.field(default="", init=False, repr=False)

    def _validate(self):
        if not self.law_class:
            raise ParamsError("controller.class: missing; give file.py:ClassName")
        self.make()  # imports the file and checks the ports before any work

    def make(self):
        """The user's system ``ClassName(period, options)``, ports checked."""
        cls = load_law_class(self.law_class, self.base_dir)
        try:
            system = cls(self.period, dict(self.options))
        except Exception as err:  # the user's constructor
            raise ParamsError(f"controller.class: {self.law_class}({self.period:g}, options) failed: "
                              f"{err.__class__.__name__}: {err}") from None
        check_law_ports(system)
        from .base import MAX_CONTROLLER_STATES

        try:
            states = system.CreateDefaultContext().num_total_states()
        except Exception as err:  # the user's system
            raise ParamsError(f"controller.class: {self.law_class}: its context cannot be made "
                              f"({err.__class__.__name__}: {err})") from None
        if states > MAX_CONTROLLER_STATES:
            raise ParamsError(f"controller.class: {self.law_class} has {states} states; at most "
                              f"{MAX_CONTROLLER_STATES}")
        return system

    def synthesize(self, params: Params) -> DesignedController:
        return DesignedController(self.type, self.period, self.delay_samples, self.make, None, None,
                                  self, {"class": self.law_class})
