"""Declarations of the physical parameters, and what is generated from them (layer 3, below
`jaxad.state`).

A physical parameter is declared once, as field metadata on the Equinox Module whose field
the physics reads (`jaxad.state.Parameters` cell-wide, `jaxad.state.SpeciesParameters` per
species): its scene key, default, allowed range, unit and doc, its conversion into code units
(µm, s, pN) and whether a fit may vary it. For example:

    viscosity: jax.Array = parameter(
        "flow.viscosity_poise", 0.01, unit="P", high=10.0, **POSITIVE, scale=POISE,
        code_unit="pN·s/µm²", doc="viscosity μ")

Everything else reads the declarations through the functions below:

- `scene_keys`: the scene keys (`Key`) per table, which `jaxad.scene.SCHEMA` and
  `jaxad.scene.SPECIES_SCHEMA` are made of, and `jaxad scene-keys` prints;
- `schema`: those keys merged with the scene's other keys (`jaxad.scene.SCHEMA`);
- `code_values`: a checked scene table's values in code units, the (name, value) pairs of
  `jaxad.scene.Scene.values`;
- `build`: the Module from those values (`jaxad.state.make_parameters`);
- `code_ranges`: each field's allowed range in code units (`jaxad.validation`);
- `key_paths`: the declared scene keys, or those a fit may vary (`jaxad.fitproblem.FITTABLE`).

Conversions. A scene value x becomes the code value x · `scale`, or 1 / (x · `scale`) with
`inverse`. A field is that value, or with `derive` a function of the values named in
`inputs` (kT of the temperature; the buoyant weight of radius and density difference): the
scene's values keep the declared scene quantity, and the field gets the derived one.
`docs/design/overview.md`, "Adding a parameter", walks through one declaration.

Every scene key, a parameter's or a setting's, is a `Key`; `check` validates one value against
it and raises `SceneError` naming the key and its allowed values (`describe`).
"""

import dataclasses
import math
from collections.abc import Callable, Iterator, Mapping

import equinox as eqx
import jax.numpy as jnp
from jax.typing import DTypeLike

POSITIVE = dict(low=0.0, low_open=True)
"""Bounds of a key that must be > 0 (spread into `parameter` or `Key`)."""

NONNEGATIVE = dict(low=0.0)
"""Bounds of a key that must be ≥ 0."""

SPECIES_TABLE = "species.NAME"
"""The table of a species key in `scene_keys`: `[species.selectin]`, `[species.integrin]`."""


@dataclasses.dataclass(frozen=True)
class Key:
    """One scene key: its default, allowed range (inclusive unless open), unit and meaning."""

    default: float | int | str | bool | list | None
    low: float | None = None
    high: float | None = None
    unit: str = ""
    doc: str = ""
    choices: tuple[str, ...] | None = None
    low_open: bool = False
    allowed: str | None = None
    """The allowed range in words, where `low`/`high` alone would misstate it (`scene.dt_s`,
    whose bounds depend on the integrator and are checked with the scene)."""


class SceneError(ValueError):
    """A scene key is unknown, mistyped or out of its allowed range."""


def _bound(value, missing):
    if value is None:
        return missing
    return str(value) if isinstance(value, int) else f"{value:g}"


def describe(key: Key) -> str:
    """A key's allowed values in words.

    Arguments: `key` the scene key.
    Returns: its `allowed` text, its choices, or its range with unit, e.g. "(0, 100000] 1/s"."""
    if key.allowed is not None:
        return key.allowed
    if key.choices is not None:
        return "one of " + ", ".join(repr(c) for c in key.choices)
    low, high = _bound(key.low, "-inf"), _bound(key.high, "inf")
    return f"{'(' if key.low_open else '['}{low}, {high}]" + (f" {key.unit}" if key.unit else "")


def check(path: str, key: Key, value: object) -> float | int | str | list:
    """Validate one value of a scene key against its `Key`.

    Arguments: `path` the key's name, "TABLE.NAME" (for messages); `key` its `Key`; `value` the
    value read from the scene, in scene units.
    Returns: the value, converted to float where the key is a real number.
    Raises: `SceneError` naming the key and its allowed values."""
    if key.choices is not None:
        if isinstance(key.default, list):
            if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
                raise SceneError(f"{path} must be a list of strings, {describe(key)}")
            for item in value:
                if item not in key.choices:
                    raise SceneError(f"{path}: unknown effect {item!r}; allowed: "
                                     + ", ".join(key.choices))
            return value
        if value not in key.choices:
            raise SceneError(f"{path} = {value!r} is not allowed; it must be {describe(key)}")
        return value
    integer = isinstance(key.default, int) and not isinstance(key.default, bool)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or (
        integer and not isinstance(value, int)
    ):
        kind = "an integer" if integer else "a number"
        raise SceneError(f"{path} must be {kind} in {describe(key)}, got {value!r}")
    if isinstance(value, float) and not math.isfinite(value):
        raise SceneError(f"{path} = {value} is not finite; allowed range {describe(key)}")
    too_low = key.low is not None and (value <= key.low if key.low_open else value < key.low)
    too_high = key.high is not None and value > key.high
    if too_low or too_high:
        raise SceneError(f"{path} = {value!r} is out of range; allowed {describe(key)}")
    return value if integer else float(value)


@dataclasses.dataclass(frozen=True)
class Declaration:
    """The declaration of one physical parameter: where it comes from and how it converts.

    - `path`: its scene key, "TABLE.NAME" (species keys "species.NAME.KEY");
    - `key`: the scene key's default, range (scene units), unit and doc;
    - `value`: the name of its code-unit value in a scene's values (None: the field's name);
    - `scale`, `inverse`: value = scene value · scale, or 1 / (scene value · scale);
    - `code_unit`: the unit of the field (µm, s, pN and their products);
    - `derive`, `inputs`: the field is `derive(*values[inputs])` instead of the value itself;
      `field_low`, `field_low_open` override its lower bound (else derived from the inputs');
    - `fittable`: whether a fit may vary the key (`jaxad.fitproblem.FitParameter`);
    - `species_defaults`: a species key's default per species (scene units);
    - `shared`: a cell-wide key (path, default, doc) whose value is the default of a species
      key for every species that sets none (`slip_on_rate.max_enhancement`).
    """

    path: str
    key: Key
    value: str | None = None
    scale: float = 1.0
    inverse: bool = False
    code_unit: str = ""
    derive: Callable | None = None
    inputs: tuple[str, ...] = ()
    field_low: float | None = None
    field_low_open: bool | None = None
    fittable: bool = True
    species_defaults: Mapping[str, float] | None = None
    shared: tuple[str, float, str] | None = None

    @property
    def table(self) -> str:
        """The scene table of the key (`SPECIES_TABLE` for a species key)."""
        return self.path.rpartition(".")[0]

    @property
    def name(self) -> str:
        """The key's name inside its table."""
        return self.path.rpartition(".")[2]

    def to_code(self, scene_value: float) -> float:
        """The code-unit value of a scene value.

        Arguments: `scene_value` in the key's scene unit.
        Returns: the value in `code_unit`."""
        value = scene_value * self.scale
        return 1.0 / value if self.inverse else value


def parameter(path: str, default: float | None, *, unit: str, doc: str, low: float | None = None,
              high: float | None = None, low_open: bool = False, **declared: object
              ) -> dataclasses.Field:
    """A Module field declared as the physical parameter of a scene key.

    Arguments: `path` the scene key, "TABLE.NAME"; `default`, `low`, `high`, `low_open`,
    `unit` and `doc` make its `Key` (scene units); `declared` the other `Declaration` fields
    (`scale`, `code_unit`, `derive`, …).
    Returns: an `eqx.field` carrying the `Declaration` in its metadata."""
    key = Key(default, low=low, high=high, unit=unit, doc=doc, low_open=low_open)
    return eqx.field(metadata={"declaration": Declaration(path, key, **declared)})


def declarations(module: type) -> Iterator[tuple[str, Declaration]]:
    """The declared fields of a Module class.

    Arguments: `module` the class (`jaxad.state.Parameters`, `jaxad.state.SpeciesParameters`).
    Returns: an iterator of (field name, `Declaration`) in field order, each declaration's
    `value` filled in; fields without a declaration (`Parameters.species`) are left out."""
    for field in dataclasses.fields(module):
        declaration = field.metadata.get("declaration")
        if declaration is not None:
            if declaration.value is None:
                declaration = dataclasses.replace(declaration, value=field.name)
            yield field.name, declaration


def scene_keys(module: type) -> dict[str, dict[str, Key]]:
    """The scene keys a Module class's declarations define.

    Arguments: `module` the class.
    Returns: table → key name → `Key`, in field order (a `shared` key comes after the species
    key it is the default of)."""
    tables: dict[str, dict[str, Key]] = {}
    for _, declaration in declarations(module):
        tables.setdefault(declaration.table, {})[declaration.name] = declaration.key
        if declaration.shared is not None:
            path, default, doc = declaration.shared
            table, _, name = path.rpartition(".")
            tables.setdefault(table, {})[name] = dataclasses.replace(
                declaration.key, default=default, doc=doc)
    return tables


def code_values(module: type, tables: Mapping[str, Mapping[str, float]]
                ) -> tuple[tuple[str, float], ...]:
    """The code-unit values of a Module class's declared keys.

    Arguments: `module` the class; `tables` checked scene tables, table → key name → value in
    scene units (a species' table as `SPECIES_TABLE`).
    Returns: (value name, value in code units) pairs in field order."""
    return tuple((declaration.value,
                  declaration.to_code(tables[declaration.table][declaration.name]))
                 for _, declaration in declarations(module))


def build(module: type, values: Mapping[str, object], dtype: DTypeLike,
          **undeclared: object) -> eqx.Module:
    """An instance of a Module class from code-unit values.

    Arguments: `module` the class; `values` value name → float or array (code units, as
    `code_values` names them); `dtype` the fields' float dtype; `undeclared` the other fields
    (`Parameters.species`).
    Returns: the instance, each declared field an array of `dtype`, derived where its
    declaration says."""
    fields = {}
    for name, declaration in declarations(module):
        if declaration.derive is None:
            field = values[declaration.value]
        else:
            field = declaration.derive(*(values[input] for input in declaration.inputs))
        fields[name] = jnp.asarray(field, dtype)
    return module(**fields, **undeclared)


def _field_range(declaration: Declaration, by_value: Mapping[str, Declaration]) -> Key:
    """The allowed range of a declared field in code units, its doc naming the scene keys."""
    if declaration.derive is None:
        key = declaration.key
        bounds = [None if bound is None else declaration.to_code(bound)
                  for bound in (key.low, key.high)]
        if declaration.inverse:  # 1/x: the bounds swap, and the new lower bound is closed
            return Key(None, low=bounds[1], high=bounds[0], unit=declaration.code_unit,
                       doc=f"1 / scene key {declaration.path}")
        return Key(None, low=bounds[0], high=bounds[1], unit=declaration.code_unit,
                   low_open=key.low_open, doc=f"scene key {declaration.path}")
    # derived: increasing in every input, so its range is that of the inputs' bounds
    inputs = [by_value[name] for name in declaration.inputs]
    low = declaration.field_low
    if low is None:
        low = declaration.derive(*(source.to_code(source.key.low) for source in inputs))
    high = declaration.derive(*(source.to_code(source.key.high) for source in inputs))
    low_open = (declaration.field_low_open if declaration.field_low_open is not None
                else all(source.key.low_open for source in inputs))
    named = " and ".join(source.path for source in inputs)
    return Key(None, low=float(low), high=float(high), unit=declaration.code_unit,
               low_open=low_open, doc=f"scene key{'s' if len(inputs) > 1 else ''} {named}")


def code_ranges(module: type) -> dict[str, Key]:
    """The allowed range of each declared field of a Module class, in code units: the scene
    key's range converted as its value is (a derived field's from its inputs', which are values
    of `module`).

    Arguments: `module` the class.
    Returns: field name → `Key` (code units; its doc names the scene keys)."""
    by_value = {declaration.value: declaration for _, declaration in declarations(module)}
    return {name: _field_range(declaration, by_value)
            for name, declaration in declarations(module)}


def key_paths(module: type, fittable_only: bool = False) -> tuple[str, ...]:
    """The scene keys a Module class declares.

    Arguments: `module` the class; `fittable_only` whether to keep only the fittable
    declarations.
    Returns: the keys' paths (species keys as species.NAME.KEY), each followed by its `shared`
    key."""
    paths = []
    for _, declaration in declarations(module):
        if declaration.fittable or not fittable_only:
            paths.append(declaration.path)
            if declaration.shared is not None:
                paths.append(declaration.shared[0])
    return tuple(paths)


def schema(settings: Mapping[str, Mapping[str, Key]], *modules: type
           ) -> dict[str, dict[str, Key]]:
    """Every scene key: the settings with the keys of the declarations added.

    Arguments: `settings` the keys that are no physical parameter, table → key name → `Key`,
    in the scene's table order; `modules` the Module classes whose declarations add keys.
    Returns: table → key name → `Key`, each table's declared keys after its settings; a table
    that only declarations use comes last.
    Raises: `ValueError` for a key both set and declared."""
    tables = {table: dict(keys) for table, keys in settings.items()}
    for module in modules:
        for table, keys in scene_keys(module).items():
            known = tables.setdefault(table, {})
            twice = sorted(set(known) & set(keys))
            if twice:
                raise ValueError(f"scene key {table}.{twice[0]} is declared twice")
            known.update(keys)
    return tables


def species_defaults(module: type, species: tuple[str, ...]) -> dict[str, dict[str, float]]:
    """The per-species defaults of the species keys that declare one
    (`Declaration.species_defaults`).

    Arguments: `module` the class (`jaxad.state.SpeciesParameters`); `species` the species'
    names.
    Returns: species name → key name → default (scene units)."""
    return {name: {declaration.name: declaration.species_defaults[name]
                   for _, declaration in declarations(module)
                   if declaration.species_defaults is not None}
            for name in species}
