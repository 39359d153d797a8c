"""The numbers printed in the paper (Framing et al., IFAC 2020), with their printed precision.

This module is the specification the reproduction is checked against; it
holds only what the paper prints, never a computed value.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["PrintedValue", "PRINTED", "PRINTED_PARAMETERS", "printed"]


@dataclass(frozen=True)
class PrintedValue:
    """A number as printed in the paper.

    Attributes
    ----------
    key : str
        Identifier (also the JSON key stem).
    label : str
        Human-readable quantity.
    value : float
        Printed value (SI units, radians for angles except ``*_deg`` keys).
    decimals : int
        Number of printed decimals; the printed precision is
        0.5 * 10**-decimals.
    where : str
        Where the paper prints it.
    """

    key: str
    label: str
    value: float
    decimals: int
    where: str

    @property
    def half_unit(self) -> float:
        """Half a unit in the last printed digit (the rounding interval half-width)."""
        return 0.5 * 10.0 ** (-self.decimals)


def _vec(key: str, label: str, values: tuple[str, ...], where: str) -> list[PrintedValue]:
    out = []
    for i, text in enumerate(values):
        decimals = len(text.split(".")[1]) if "." in text else 0
        out.append(PrintedValue(f"{key}[{i}]", f"{label}[{i}]", float(text), decimals, where))
    return out


#: Every number of Sections 2-4 the reproduction compares against.
PRINTED: list[PrintedValue] = [
    *_vec("K_lqr4", "K_LQR,4x4", ("-0.1", "-2.04", "-90.23", "-14.97"), "Sec. 3.2"),
    *_vec("K_lqr3", "K_LQR,3x3", ("-2", "-88.75", "-14.73"), "Sec. 3.1"),
    PrintedValue("G_num[s^2]", "G(s) numerator s^2", -27.96, 2, "Sec. 3.1, Eq. 12"),
    PrintedValue("G_num[s^0]", "G(s) numerator s^0", 1297.0, 0, "Sec. 3.1, Eq. 12"),
    PrintedValue("G_den[s^3]", "G(s) denominator s^3", 22.11, 2, "Sec. 3.1, Eq. 12"),
    PrintedValue("G_den[s^2]", "G(s) denominator s^2", 157.6, 1, "Sec. 3.1, Eq. 12"),
    PrintedValue("G_den[s^1]", "G(s) denominator s^1", 365.3, 1, "Sec. 3.1, Eq. 12"),
    PrintedValue("equilibrium_tilt_deg", "equilibrium tilt [deg]", 10.5, 1, "Sec. 4.1"),
    PrintedValue("servo_K", "servo static gain K", 1.0, 0, "Sec. 2.2"),
    PrintedValue("servo_t_em", "servo t_EM, 1st-order fit [s]", 0.0994, 4, "Sec. 2.2"),
]

#: The parameters of Table 1 and Section 2.2 as printed: (params key, printed text).
PRINTED_PARAMETERS: dict[str, str] = {
    "robot.m": "0.933",
    "robot.l": "0.0857",
    "servo.t_em": "0.0994",
}

#: The P gain the paper uses for the Nyquist diagram (Fig. 5).
KP_NYQUIST = 0.58


def printed(key: str) -> PrintedValue:
    """The printed value with this key."""
    for value in PRINTED:
        if value.key == key:
            return value
    raise KeyError(key)
