"""Measured data for fits (layer 8): the general flow-chamber format, and E10's genotype rows as a
preset converted to it.

General format (`load_data`): a CSV whose columns are scene keys in dotted form (for example
`species.integrin.wall_density_per_um2`, `flow.shear_rate_per_s`), plus
`mean_velocity_um_per_s` and `sem_um_per_s`; optionally `paused_fraction` with
`paused_fraction_sem`, `weight` (a row's χ² counts `weight` times) and `label` (free text for the
report and the figure). Lines starting with # are comments. Each row is the scene given with
`--scene` with that row's keys set; a blank scene-key cell keeps the scene's value. The keys are
those a `[sweep]` may set (`jaxad.sweep.axis_key`: numeric, outside [scene] and [analysis]),
checked with the scene's own ranges (`jaxad.scene.SCHEMA`, `SPECIES_SCHEMA`, `parse_scene`).

A malformed file raises `DataError` naming the row (and file line) and the column: an unknown
key, a value that is not a plain number or is out of its range (with the key's unit and allowed
range), a missing sem, two rows that give the same scene, and (`check_columns_against`) a fitted
parameter that is also a data column.

E10 preset (`load_rolling_data`, `from_genotype_rows`): one row per (source, genotype) with its
mean and sem in vivo; a genotype is a knockout, written in scene keys as a limiting ligand
density of 0 (`GENOTYPE_SETTINGS`), at the row's wall shear rate or E10's 1000 1/s, on E10's
constants (`E10_SPECIES`). Units: velocities µm/s, everything else in the scene's units.
"""

import csv
import dataclasses
import math
import re
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import tomllib

from .parameters import Key, SceneError, check
from .scene import (
    PARAMETER_KEYS,
    SCHEMA,
    SPECIES_SCHEMA,
    Scene,
    parse_scene,
    read_scene_text,
)

VELOCITY, VELOCITY_SEM = "mean_velocity_um_per_s", "sem_um_per_s"
PAUSED, PAUSED_SEM = "paused_fraction", "paused_fraction_sem"
WEIGHT, LABEL = "weight", "label"
MEASURED_COLUMNS = (VELOCITY, VELOCITY_SEM, PAUSED, PAUSED_SEM, WEIGHT, LABEL)
"""The general format's columns that are not scene keys."""


class DataError(ValueError):
    """A data file is malformed; the message names the row (or line) and the column."""


@dataclasses.dataclass(frozen=True)
class Measurement:
    """One measured condition: the scene keys it sets ((key, value) pairs in scene units), its
    mean velocity and sem (µm/s), optionally its paused fraction and sem (dimensionless), its
    weight in the χ², a label, and where it came from (`row` from 1, `line` in the file; 0 for
    data made in code)."""

    settings: tuple[tuple[str, float], ...]
    velocity_um_per_s: float
    velocity_sem_um_per_s: float
    paused_fraction: float | None = None
    paused_fraction_sem: float | None = None
    weight: float = 1.0
    label: str = ""
    row: int = 0
    line: int = 0

    @property
    def where(self) -> str:
        """"row R (line L)" or "row R"; used in messages."""
        return f"row {self.row} (line {self.line})" if self.line else f"row {self.row}"


@dataclasses.dataclass(frozen=True)
class FitData:
    """Measurements on one base scene: `document` the scene's TOML document (dict, without
    [sweep]), `measurements` a tuple of `Measurement`, `source` a name for messages."""

    document: dict
    measurements: tuple[Measurement, ...]
    source: str = "<data>"

    @property
    def columns(self) -> tuple[str, ...]:
        """The scene keys any measurement sets, in first-seen order."""
        seen = {}
        for measurement in self.measurements:
            for key, _ in measurement.settings:
                seen.setdefault(key, None)
        return tuple(seen)


def _message(error):
    return str(error).removeprefix("[sweep] ")


def column_key(path: str, scene: Scene) -> Key:
    """The schema `jaxad.scene.Key` of a scene key a data column or a fit parameter may set
    (numeric, outside [scene] and [analysis], its species in `scene`).

    Arguments: `path` the dotted scene key; `scene` the base scene.
    Returns: its `Key`. Raises: `SceneError` if it may not be set."""
    from .sweep import axis_key

    return axis_key(path, scene)


def read_document(scene_path: str | Path) -> tuple[dict, str]:
    """The TOML document of a scene file or a shipped scene's name `scene_path`.

    Returns: `(document without [sweep], source)`. Raises: `SceneError` if not valid TOML."""
    text, source = read_scene_text(scene_path)
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise SceneError(f"{source}: not valid TOML: {error}") from None
    document.pop("sweep", None)
    return document, source


def with_settings(document: dict, settings: Iterable[tuple[str, object]]) -> dict:
    """A copy of a scene document with some keys set; `document` is not changed.

    Arguments: `document` a parsed scene; `settings` (dotted key, value) pairs in scene units.
    Returns: the new document."""
    copy = {name: (dict(table) if isinstance(table, dict) else table)
            for name, table in document.items()}
    copy["species"] = {name: dict(table) for name, table in document.get("species", {}).items()}
    for path, value in settings:
        *tables, key = path.split(".")
        target = copy
        for table in tables:
            target = target.setdefault(table, {})
        target[key] = value
    return copy


_NUMBER_WITH_TEXT = re.compile(r"^\s*[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?\s*\S+")


def _number(text, where, column, unit):
    """A finite float from a CSV cell, or `DataError` naming `where` and `column`."""
    try:
        value = float(text)
    except ValueError:
        if _NUMBER_WITH_TEXT.match(text):
            raise DataError(f"{where}, column {column}: {text.strip()!r} is not a plain number;"
                            f" give the number alone, in {unit or 'the column unit'}") from None
        raise DataError(f"{where}, column {column}: {text.strip()!r} is not a number") from None
    if not math.isfinite(value):
        raise DataError(f"{where}, column {column}: {text.strip()} is not finite")
    return value


def _measured(record, where, has):
    """(velocity, sem, paused, paused sem, weight) of one row's measured columns."""
    def value(column, unit, low, low_open=False, high=math.inf, required=True):
        text = record.get(column, "").strip() if has(column) else ""
        if not text:
            if required:
                raise DataError(f"{where}, column {column}: empty; a number in {unit} is "
                                "required")
            return None
        number = _number(text, where, column, unit)
        if number < low or (low_open and number == low) or number > high:
            allowed = f"{'(' if low_open else '['}{low:g}, {high:g}]"
            raise DataError(f"{where}, column {column}: {number:g} is out of range; allowed "
                            f"{allowed} {unit}".rstrip())
        return number

    velocity = value(VELOCITY, "µm/s", 0.0)
    sem = value(VELOCITY_SEM, "µm/s", 0.0, low_open=True)
    paused = value(PAUSED, "", 0.0, high=1.0, required=False)
    paused_sem = value(PAUSED_SEM, "", 0.0, low_open=True, required=paused is not None)
    if paused_sem is not None and paused is None:
        raise DataError(f"{where}, column {PAUSED}: empty, but {PAUSED_SEM} is given")
    weight = value(WEIGHT, "", 0.0, low_open=True, required=False)
    return velocity, sem, paused, paused_sem, 1.0 if weight is None else weight


def _header(path, numbered):
    if not numbered:
        raise DataError(f"{path}: no header line; expected scene-key columns and "
                        f"{VELOCITY}, {VELOCITY_SEM}")
    line, text = numbered[0]
    header = [name.strip() for name in next(csv.reader([text]))]
    for required in (VELOCITY, VELOCITY_SEM):
        if required not in header:
            raise DataError(f"{path}: line {line}, column {required}: missing from the header "
                            "(a missing sem is an error: give each row's standard error)")
    repeated = sorted({name for name in header if header.count(name) > 1})
    if repeated:
        raise DataError(f"{path}: line {line}, column {repeated[0]}: appears twice in the header")
    return line, header


def _scene_columns(path, header_line, header, scene):
    """The header's scene-key columns with their schema keys, or `DataError` for an unknown one."""
    keys = {}
    for column in header:
        if column in MEASURED_COLUMNS:
            continue
        try:
            keys[column] = column_key(column, scene)
        except SceneError as error:
            raise DataError(f"{path}: line {header_line}, column {column}: unknown scene key: "
                            f"{_message(error)}") from None
    return keys


def _settings(record, where, keys):
    """The (key, value) pairs a row sets, each checked against its key's unit and range."""
    settings = []
    for column, key in keys.items():
        text = record[column].strip()
        if not text:
            continue
        number = _number(text, where, column, key.unit)
        try:
            check(column, key, number)
        except SceneError as error:
            raise DataError(f"{where}, column {column}: {error}") from None
        settings.append((column, number))
    return tuple(settings)


def _data_lines(path):
    """(line number, text) of a CSV's lines that are neither blank nor comments (#);
    `DataError` if the file is not UTF-8 text."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except UnicodeDecodeError as error:
        raise DataError(f"{path}: not UTF-8 text: {error}") from None
    return [(number, text) for number, text in enumerate(lines, 1)
            if text.strip() and not text.lstrip().startswith("#")]


def load_data(path: str | Path, scene: str | Path) -> FitData:
    """The measurements of a general-format CSV (module docstring) on a base scene.

    Arguments: `path` the CSV file; `scene` the base scene's file path or shipped name.
    Returns: the `FitData`. Raises: `DataError` or `SceneError` if malformed."""
    path = Path(path)
    document, source = read_document(scene)
    base = parse_scene(document, source=source)
    numbered = _data_lines(path)
    header_line, header = _header(path, numbered)
    keys = _scene_columns(path, header_line, header, base)
    measurements = []
    for row, (line, text) in enumerate(numbered[1:], start=1):
        where = f"{path}: row {row} (line {line})"
        fields = next(csv.reader([text]))
        if len(fields) != len(header):
            column = header[min(len(fields), len(header) - 1)]
            raise DataError(f"{where}, column {column}: {len(fields)} fields, the header has "
                            f"{len(header)}")
        record = dict(zip(header, fields, strict=True))
        velocity, sem, paused, paused_sem, weight = _measured(record, where, header.__contains__)
        measurements.append(Measurement(
            settings=_settings(record, where, keys), velocity_um_per_s=velocity,
            velocity_sem_um_per_s=sem, paused_fraction=paused, paused_fraction_sem=paused_sem,
            weight=weight, label=record.get(LABEL, "").strip(), row=row, line=line))
    if not measurements:
        raise DataError(f"{path}: no data rows after the header (line {header_line})")
    data = FitData(document=document, measurements=tuple(measurements), source=str(path))
    check_scenes(data, refuse_duplicates=True)
    return data


def row_scene(data: FitData, measurement: Measurement,
              overrides: Iterable[tuple[str, float]] = ()) -> Scene:
    """The parsed scene of one measurement.

    Arguments: `data` the measurements; `measurement` one of them; `overrides` more (key,
    value) pairs (scene units), set last.
    Returns: the `Scene`."""
    return parse_scene(with_settings(data.document, (*measurement.settings, *overrides)),
                       source=f"{data.source}, {measurement.where}")


def check_scenes(data: FitData, refuse_duplicates: bool = False) -> None:
    """Parse every measurement's scene (`DataError` naming the row and, where the scene names
    it, the column); with `refuse_duplicates`, also refuse two rows that give the same scene."""
    import warnings

    from .scene import TimeStepWarning

    seen = {}
    for measurement in data.measurements:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", TimeStepWarning)
                scene = row_scene(data, measurement)
        except SceneError as error:
            text = str(error)
            column = next((key for key, _ in measurement.settings if key in text), None)
            named = f", column {column}" if column else ""
            raise DataError(f"{data.source}: {measurement.where}{named}: {text}") from None
        identity = (scene.static, scene.values)
        if refuse_duplicates and identity in seen:
            first = seen[identity]
            columns = ", ".join(key for key, _ in measurement.settings) or "(none set)"
            shown = ", ".join(f"{key} = {value:g}" for key, value in measurement.settings)
            raise DataError(
                f"{data.source}: {measurement.where}, columns {columns}: duplicates "
                f"{first.where}, the same scene ({shown or 'the scene as given'})"
                "; merge them into one row (their weighted mean and its sem), or add the column "
                "that tells them apart")
        seen.setdefault(identity, measurement)


def check_columns_against(data: FitData, parameter_names: Sequence[str]) -> None:
    """`DataError` if a fitted parameter is also a data column (a key is measured per row or
    fitted, not both)."""
    columns = data.columns
    for name in parameter_names:
        if name in columns:
            first = next(m for m in data.measurements if name in dict(m.settings))
            raise DataError(f"{data.source}: {first.where}, column {name}: this key is also a "
                            f"fitted parameter (--parameter {name}); a key is either set per row "
                            "or fitted, not both")


def all_keys() -> list[str]:
    """Every numeric scene key a column may name (species keys as species.NAME.KEY): the
    physical parameters' (`jaxad.scene.PARAMETER_KEYS`), in the order of the scene's tables."""
    keys = [f"{table}.{name}" for table, schema in SCHEMA.items() for name in schema]
    return [key for key in keys + [f"species.NAME.{name}" for name in SPECIES_SCHEMA]
            if key in PARAMETER_KEYS]


# --- E10's genotype rows: a preset converted to the general format ---------------------------

DATA_PATH = Path(__file__).parent / "data" / "in_vivo_rolling.csv"
COLUMNS = ("source", "genotype", "mean_um_per_s", "sem_um_per_s", "wall_shear_rate_per_s",
           "note")

GENOTYPE_SETTINGS = {
    "wild-type": (),
    "CD18-/-": (("species.integrin.wall_density_per_um2", 0.0),),
    "E-selectin-/-": (("species.selectin.wall_density_per_um2", 0.0),),
}
"""Each genotype in scene keys (E10): CD18-/- cells lack β2 integrins, E-selectin-/- mice the
selectin, so no bond of that species forms; either is written as a limiting (wall) density of 0,
which forms none. Both species stay in the scene, so every genotype runs in one batch."""

GENOTYPE_SPECIES = {"wild-type": ("selectin", "integrin"), "CD18-/-": ("selectin",),
                    "E-selectin-/-": ("integrin",)}
"""The species that form bonds in each genotype."""

E10_SHEAR_RATE_PER_S = 1000.0
E10_SPECIES = {
    "selectin": dict(gamma_angstrom=0.18, kr0_per_s=2.4, kf0_per_s=84.0),
    "integrin": dict(kr0_per_s=0.1),
}
"""E10's constants (docs/results/studies.md): E-selectin γ = 0.18 Å, k_r0 = 2.4 1/s,
k_f0 = 84 1/s; activated integrin k_r0 = 0.1 1/s; the rest the defaults of
docs/design/overview.md."""

DEFAULT_RELATIVE_ERROR = 0.2
"""σ of an E10 row that gives no sem, as a fraction of its mean (a typical spread of in vivo mean
rolling velocities between studies of the same model, e.g. wild-type 4.8 vs 7 µm/s)."""


@dataclasses.dataclass(frozen=True)
class Row:
    """One E10 row: a measured mean velocity (µm/s) with its sem (None if not given) and shear
    rate (1/s; None: E10's)."""

    line: int
    source: str
    genotype: str
    mean_um_per_s: float
    sem_um_per_s: float | None
    wall_shear_rate_per_s: float | None
    note: str


def _rolling_number(text, path, line, column, required, positive):
    if text.strip() == "":
        if required:
            raise DataError(f"{path}: line {line}, column {column}: empty; a number is required")
        return None
    value = _number(text, f"{path}: line {line}", column, "")
    if value < 0 or (positive and value == 0):
        allowed = "(0, inf)" if positive else "[0, inf)"
        raise DataError(f"{path}: line {line}, column {column}: {value:g} is out of range; "
                        f"allowed {allowed}")
    return value


def load_rolling_data(path: str | Path = DATA_PATH) -> list[Row]:
    """E10 rows (`Row`) of a rolling-velocity CSV in the format of
    `jaxad/data/in_vivo_rolling.csv` (lines starting with # are comments).

    Arguments: `path` the CSV file. Returns: its rows. Raises: `DataError` if malformed."""
    path = Path(path)
    numbered = _data_lines(path)
    if not numbered:
        raise DataError(f"{path}: no header line; expected columns {', '.join(COLUMNS)}")
    header_line, header_text = numbered[0]
    header = [name.strip() for name in next(csv.reader([header_text]))]
    missing = [name for name in COLUMNS if name not in header]
    if missing:
        raise DataError(f"{path}: line {header_line}, column {missing[0]}: missing from the "
                        f"header; expected columns {', '.join(COLUMNS)}")
    rows = []
    for line, text in numbered[1:]:
        fields = next(csv.reader([text]))
        if len(fields) != len(header):
            raise DataError(f"{path}: line {line}: {len(fields)} fields, the header has "
                            f"{len(header)} (column {header[min(len(fields), len(header) - 1)]})")
        record = dict(zip(header, fields, strict=True))
        if not record["genotype"].strip():
            raise DataError(f"{path}: line {line}, column genotype: empty")
        def number(column, required, positive, record=record, line=line):
            return _rolling_number(record[column], path, line, column, required, positive)
        rows.append(Row(
            line=line, source=record["source"].strip(), genotype=record["genotype"].strip(),
            mean_um_per_s=number("mean_um_per_s", True, True),
            sem_um_per_s=number("sem_um_per_s", False, False),
            wall_shear_rate_per_s=number("wall_shear_rate_per_s", False, True),
            note=record["note"].strip()))
    if not rows:
        raise DataError(f"{path}: no data rows after the header (line {header_line})")
    return rows


def is_rolling_data(path: str | Path) -> bool:
    """Whether a CSV is in E10's genotype format (its header has a genotype column)."""
    for text in Path(path).read_text(encoding="utf-8", errors="replace").splitlines():
        if text.strip() and not text.lstrip().startswith("#"):
            return "genotype" in [name.strip() for name in next(csv.reader([text]))]
    return False


def map_rows(rows: Iterable[Row], genotypes: Sequence[str] = tuple(GENOTYPE_SETTINGS)
             ) -> tuple[list[Row], dict[int, str]]:
    """The rows whose genotype maps to a scene.

    Arguments: `rows` E10 rows; `genotypes` the genotypes to use.
    Returns: `(used rows, {line: reason} for the rows not used)`."""
    used, skipped = [], {}
    for row in rows:
        if row.genotype in genotypes:
            used.append(row)
        else:
            skipped[row.line] = (f"{row.genotype!r} maps to no scene (used: "
                                 + ", ".join(genotypes) + ")")
    return used, skipped


def e10_document(species_values: Mapping[str, Mapping[str, float]] = E10_SPECIES) -> dict:
    """The base scene document of E10: both species at `species_values` (species → scene key →
    value, scene units), at E10's shear rate."""
    return {"flow": {"shear_rate_per_s": E10_SHEAR_RATE_PER_S},
            "species": {name: dict(species_values.get(name, {}))
                        for name in ("selectin", "integrin")}}


def genotype_settings(genotype: str, shear_rate_per_s: float | None = None
                      ) -> tuple[tuple[str, float], ...]:
    """The (scene key, value) pairs of one genotype at `shear_rate_per_s` (1/s; None: E10's).

    Raises: `DataError` for a genotype that maps to no scene."""
    if genotype not in GENOTYPE_SETTINGS:
        raise DataError(f"genotype {genotype!r} maps to no scene; allowed: "
                        + ", ".join(GENOTYPE_SETTINGS))
    return (("flow.shear_rate_per_s", shear_rate_per_s or E10_SHEAR_RATE_PER_S),
            *GENOTYPE_SETTINGS[genotype])


def from_genotype_rows(rows: Iterable[Row],
                       species_values: Mapping[str, Mapping[str, float]] = E10_SPECIES,
                       source: str = "<E10 rows>") -> FitData:
    """E10 rows (`Row`; those of other genotypes are dropped, `map_rows`) as general-format
    `FitData` on `e10_document(species_values)`. A row without sem takes
    `DEFAULT_RELATIVE_ERROR` × its mean; rows of one genotype and shear rate share a scene (they
    are separate measurements of it)."""
    used, _ = map_rows(rows)
    measurements = tuple(Measurement(
        settings=genotype_settings(row.genotype, row.wall_shear_rate_per_s),
        velocity_um_per_s=row.mean_um_per_s,
        velocity_sem_um_per_s=(row.sem_um_per_s if row.sem_um_per_s is not None
                               else DEFAULT_RELATIVE_ERROR * row.mean_um_per_s),
        label=f"{row.genotype} {row.source.split(' ')[0]}".strip(),
        row=number, line=row.line) for number, row in enumerate(used, start=1))
    return FitData(document=e10_document(species_values), measurements=measurements,
                   source=source)
