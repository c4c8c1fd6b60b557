"""The source's published statements about its two-receptor state diagram at G = 100 1/s and
integrin k_f0 1000 1/s, as points with the state it reports (layer 1: data).

They are the calibration targets of docs/design/model.md ("Calibration"); `jaxad diagram`
marks them on its map (published state against the map's own), and `experiments/fidelity.py`
checks each with its uncertainty. Densities are wall densities, (selectin, ICAM-1) per µm².
"""

from typing import NamedTuple


class PublishedState(NamedTuple):
    """One published point: wall densities (1/µm²), the state the source reports, and where."""

    selectin_per_um2: float
    icam_per_um2: float
    state: str
    statement: str


SHEAR_RATE_PER_S = 100.0
INTEGRIN_ON_RATE_PER_S = 1000.0

PUBLISHED_STATES = (
    PublishedState(1.0, 0.0, "no_adhesion", "Fig. 2 sample trajectory, V/V_H 0.60"),
    PublishedState(10.0, 0.0, "rolling", "Fig. 2 sample trajectory, V/V_H 0.04"),
    PublishedState(10.0, 4.0, "firm_adhesion", "Fig. 2 sample trajectory, V/V_H 0.003"),
    PublishedState(30.0, 0.0, "rolling", "selectin 30 alone rolls"),
    PublishedState(100.0, 0.0, "firm_adhesion", "above selectin 60 adhesion is firm"),
    PublishedState(0.0, 3.0, "rolling", "ICAM-1 3 alone rolls"),
    PublishedState(30.0, 3.0, "firm_adhesion", "(30, 3) is firm for k_f0,int > 100 1/s"),
    PublishedState(0.0, 6.0, "firm_adhesion", "above ICAM-1 4 adhesion is firm"),
)
"""The source's states at (selectin, ICAM-1), integrin k_f0 1000 1/s, G 100 1/s."""
