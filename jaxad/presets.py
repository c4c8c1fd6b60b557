"""Model presets and conventions of a scene (layer 3, beside `jaxad.scene`).

The model's conventions are static choices (`[model]`: depletion, on rate, slip form, capture
limit) and the optional effects; a preset (`[model] preset`) gives their defaults, some table
keys and each species' bond stiffness and E. `jaxad.scene.parse_scene` fills a scene's preset
in (`with_preset`) before it checks the keys, and takes each species' constants from it
(`preset_species`). docs/design/model.md explains the conventions and the calibration.
"""

from collections.abc import Mapping

from .parameters import SceneError
from .physics import kinetics

EFFECTS = ("gravity", "repulsion", "slip_on_rate", "tether_extraction", "trajectory")
"""Optional effects a scene may enable. Each adds its terms to the compiled step, or nothing."""

DEFAULT_EFFECTS = ("gravity", "repulsion", "slip_on_rate")
"""Effects of the calibrated model when a scene names none (the literal preset drops slip)."""

DEPLETION_RULES = ("contact_disk", "both_sides", "all_bonds")
"""Which bonds deplete the contact disk's free molecules: those whose wall anchors lie in the
disk (the classic algorithm's "unbound molecules in the contact area"); the same and, on the
excess side, those whose sphere anchors lie over it, so that a finite excess-side density caps
the bonds ("both_sides"); or every bond of the species (jaxad's first reading, which capped
bonds at ρ·A_c). docs/design/model.md."""

ON_RATE_CONVENTIONS = ("per_molecule", "per_pair")
"""What k_f0 is per: one limiting molecule, or one receptor–ligand pair (times the partners
within reach). `jaxad.state.SpeciesParameters.on_rate_per_limiting_molecule`."""

SLIP_FORMS = kinetics.SLIP_FORMS
"""Forms of the slip factor (`jaxad.physics.kinetics.slip_on_rate_factor`)."""

CAPTURE_LIMITS = ("none", "swept_flux")
"""Bound on the formation rate of a moving cell: none, or the flux of fresh molecules its
contact disk sweeps (each wall molecule passing under the disk binds at most once;
`jaxad.physics.formation.swept_capture_rate`, docs/design/model.md)."""

KINETICS_MODES = ("exact", "smoothed")
"""Bond kinetics: hard thresholds on integrated hazards, or sigmoid-weighted slots whose
forward statistics approach the exact mode as the smoothing temperature goes to 0 and whose
gradients flow through event timing (`jaxad.kinetics_modes.SmoothedKinetics`,
docs/results/gradients.md)."""

CALIBRATED_SPECIES = {
    "selectin": {"bond_stiffness_dyn_per_cm": 0.4, "max_enhancement": 12.0},
    "integrin": {"bond_stiffness_dyn_per_cm": 1.0, "max_enhancement": 1.1},
}
"""Each species' two constants in the calibrated model: the force law's stiffness σ_b (dyn/cm
= pN/nm; plausible 0.04–5) and E, the intrinsic reaction rate of the encounter complex over k_f0
(in_series; plausible 1–100). Chosen by the model search (`experiments/model_search.py`)
against the fidelity scorecard (`experiments/fidelity.py`), with the shared slip constants
D = 0.003 µm²/s and ℓ = 10 nm (docs/design/model.md, "Calibration")."""

PREVIOUS_SPECIES = {name: {"bond_stiffness_dyn_per_cm": 0.73, "max_enhancement": 20.0}
                    for name in ("selectin", "integrin")}
"""The previous calibrated model's constants: one fitted stiffness, σ_b 0.73 dyn/cm, for both
species, and the shared E 20."""

DEFAULT_PRESET = "calibrated"
"""The preset of a scene that names none (`[model] preset`)."""

PRESETS = {
    "calibrated": dict(depletion="contact_disk", on_rate="per_molecule",
                       slip_form="in_series", capture_limit="swept_flux",
                       effects=list(DEFAULT_EFFECTS), species=CALIBRATED_SPECIES),
    "literal": dict(depletion="all_bonds", on_rate="per_molecule",
                    slip_form="one_plus_peclet", capture_limit="none",
                    effects=["gravity", "repulsion"]),
    "previous": dict(depletion="contact_disk", on_rate="per_molecule",
                     slip_form="saturating", capture_limit="none",
                     effects=list(DEFAULT_EFFECTS), species=PREVIOUS_SPECIES,
                     tables={"slip_on_rate": {"diffusivity_um2_per_s": 0.01,
                                              "max_enhancement": 20.0}}),
}
"""Model presets (`[model] preset`): the defaults of the convention keys, the effects, table
keys (`tables`), and each species' two constants (`species`; for "literal", the source read
literally, the on rate's σ as the bond's stiffness). "previous" is the calibrated model before
the diagram-shape search (saturating slip, D 0.01 µm²/s, E 20, σ_b 0.73 dyn/cm for both
species), kept to reproduce results made with it. Keys a scene sets explicitly win."""

PRESET_CONVENTIONS = ("depletion", "on_rate", "slip_form", "capture_limit")
"""The `[model]` keys every preset gives a default."""

CALIBRATED_BOND_STIFFNESS_DYN_PER_CM = {name: constants["bond_stiffness_dyn_per_cm"]
                                        for name, constants in CALIBRATED_SPECIES.items()}
"""Each species' force-law stiffness σ_b (dyn/cm) in the calibrated model."""


def preset_species(name: str, sections: Mapping[str, Mapping[str, object]],
                   document: Mapping[str, object]) -> dict[str, float]:
    """A species' two constants from the preset (`PRESETS[...]["species"]`), or for "literal"
    the on rate's σ as the bond stiffness; a scene (or preset) that sets `[slip_on_rate]
    max_enhancement` gives that E to every species that sets none.

    Arguments: `name` the species ("selectin", "integrin"); `sections` the scene's checked
    tables; `document` the scene as given (with its preset's tables).
    Returns: {"bond_stiffness_dyn_per_cm": σ_b (dyn/cm), "max_enhancement": E
    (dimensionless)}."""
    preset = PRESETS[sections["model"]["preset"]]
    if "species" in preset:
        constants = dict(preset["species"][name])
    else:
        constants = {"bond_stiffness_dyn_per_cm": sections["bonds"]["spring_constant_dyn_per_cm"],
                     "max_enhancement": sections["slip_on_rate"]["max_enhancement"]}
    if "max_enhancement" in document.get("slip_on_rate", {}):
        constants["max_enhancement"] = sections["slip_on_rate"]["max_enhancement"]
    return constants


def with_preset(document: Mapping[str, object]) -> dict[str, object]:
    """A scene with its preset's defaults (`PRESETS`) filled in where it sets nothing.

    Arguments: `document` the scene as a parsed TOML dict.
    Returns: a new dict; `document` is not changed.
    Raises: `SceneError` for an unknown preset or a `[model]` that is not a table."""
    model = document.get("model", {})
    if not isinstance(model, dict):
        raise SceneError("[model] must be a table")
    preset_name = model.get("preset", DEFAULT_PRESET)
    preset = PRESETS.get(preset_name) if isinstance(preset_name, str) else None
    if preset is None:
        raise SceneError(f"model.preset = {preset_name!r} is not allowed; it must be one of "
                         + ", ".join(repr(name) for name in PRESETS))
    filled = dict(document)
    filled["model"] = {**{key: preset[key] for key in PRESET_CONVENTIONS}, **model}
    scene_table = document.get("scene", {})
    if isinstance(scene_table, dict) and "effects" not in scene_table:
        filled["scene"] = {**scene_table, "effects": list(preset["effects"])}
    for table, keys in preset.get("tables", {}).items():
        given = document.get(table, {})
        if isinstance(given, dict):
            filled[table] = {**keys, **given}
    return filled
