"""Units and physical constants (layer 1).

jaxad works in **micrometres (µm), seconds (s) and piconewtons (pN)** throughout. Derived units:
energy pN·µm (1 pN·µm = 1e-18 J), viscosity pN·s/µm² (1 P = 0.1 Pa·s = 0.1 pN·s/µm²),
spring constant pN/µm (1 dyn/cm = 1e-3 N/m = 1e3 pN/µm), density of mass pN·s²/µm⁴ is never
needed because gravity enters only as a buoyant weight per volume, pN/µm³.

In these units no quantity of the model is near float32's limits (kT = 4.11e-3 pN·µm, not
4.11e-21 J), which is the point of the choice (docs/design/model.md).
"""

from jax.typing import ArrayLike

# --- conversions into code units -------------------------------------------------------------
ANGSTROM = 1e-4
"""One ångström in µm."""

NANOMETRE = 1e-3
"""One nanometre in µm."""

DYN_PER_CM = 1e3
"""One dyn/cm in pN/µm (spring constants)."""

POISE = 0.1
"""One poise in pN·s/µm²."""

G_PER_CM3_TIMES_GRAVITY = 1e3 * 9.80665 * 1e-6
"""Buoyant weight per volume, in pN/µm³, of a density difference of 1 g/cm³ under standard
gravity g = 9.80665 m/s²: 1e3 kg/m³ · 9.80665 m/s² = 9806.65 N/m³ = 9.80665e-3 pN/µm³."""

BOLTZMANN_PN_UM_PER_K = 1.380649e-23 * 1e18
"""Boltzmann's constant in pN·µm/K (CODATA 2018, exact: 1.380649e-23 J/K)."""


def thermal_energy(temperature_kelvin: ArrayLike) -> ArrayLike:
    """kT, the thermal energy (4.114e-3 pN·µm at 298 K).

    Arguments: `temperature_kelvin` the absolute temperature T (K).
    Returns: kT in pN·µm."""
    return BOLTZMANN_PN_UM_PER_K * temperature_kelvin
