"""No import cycle anywhere in the repository, and the layers of `jaxad/__init__.py` hold.

The graph is read from the sources with `ast`, not by importing them: every `.py` file under
`jaxad/`, `benchmarks/`, `experiments/` and `tests/` is a node, and every import statement in
it is an edge, wherever it stands: at the top, inside a function, and under
`if TYPE_CHECKING:` too (a type-only import still ties the two modules together, and a cycle
through one breaks as soon as someone moves it out of the guard). Relative imports are
resolved against the importing module's package; `from pkg import x` is an edge to the
submodule `pkg.x` where `x` is one, else to `pkg` (its `__init__.py`). The scripts import
each other through `sys.path` (`import accuracy_cost`): a bare name resolves to a file of the
importing script's own folder first, then of `benchmarks/`, `experiments/` or `tests/`.
Imports of modules outside the repository are left out, and so is the implicit edge from a
module to the packages above it (Python runs `jaxad/sweep/__init__.py` before
`jaxad/sweep/spec.py`, but that is no import that `spec` makes).
"""

import ast
import graphlib
from pathlib import Path

import jaxad
from jaxad import LAYERS

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = "jaxad"
SCRIPT_FOLDERS = ("benchmarks", "experiments", "tests")


def _module_names():
    """{module name: file}: `jaxad.sweep.spec` for the package, `benchmarks/throughput` for a
    script (a file of a script folder, which Python knows by its bare name)."""
    names = {}
    for path in sorted((ROOT / PACKAGE).rglob("*.py")):
        parts = path.relative_to(ROOT).with_suffix("").parts
        names[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    for folder in SCRIPT_FOLDERS:
        for path in sorted((ROOT / folder).glob("*.py")):
            names[f"{folder}/{path.stem}"] = path
    return names


MODULES = _module_names()


def _resolve(module, name):
    """The repository module that `import name` in `module` means, or None (outside it)."""
    if name == PACKAGE or name.startswith(PACKAGE + "."):
        while name not in MODULES and "." in name:  # `import jaxad.x.y` of a name in x
            name = name.rsplit(".", 1)[0]
        return name if name in MODULES else None
    if "/" not in module:
        return None
    head = name.split(".")[0]
    folders = (module.split("/")[0], *SCRIPT_FOLDERS)
    return next((f"{folder}/{head}" for folder in folders if f"{folder}/{head}" in MODULES),
                None)


def _package_of(module):
    """The package that a relative import in `module` starts from (itself for a package)."""
    is_package = MODULES[module].name == "__init__.py"
    return module if is_package else module.rsplit(".", 1)[0]


def imports(module):
    """The repository modules that `module` imports, each once, in every statement of its
    file (the module docstring says which)."""
    tree = ast.parse(MODULES[module].read_text(), filename=str(MODULES[module]))
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(_resolve(module, alias.name) for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # `from ..x import y`: from the package `level - 1` above
                package = _package_of(module).split(".")
                base = ".".join(package[:len(package) - node.level + 1] + [base] * bool(base))
            for alias in node.names:
                submodule = f"{base}.{alias.name}"
                found.add(submodule if submodule in MODULES else _resolve(module, base))
    found.discard(None)
    return found


def import_graph():
    """{module: the repository modules it imports} over the whole repository."""
    return {module: imports(module) for module in MODULES}


GRAPH = import_graph()


def cycle(graph):
    """A cycle of `graph` ({node: nodes it imports}) as a list of nodes, each importing the
    next and the last the first; None if it has none."""
    try:
        tuple(graphlib.TopologicalSorter(graph).static_order())
    except graphlib.CycleError as error:
        return list(reversed(error.args[1][1:]))
    return None


def test_the_repository_has_no_import_cycle():
    found = cycle(GRAPH)
    assert found is None, "import cycle: " + " → ".join(found + found[:1])


def test_an_import_back_up_would_be_found():
    """The check above fails on the cycle this repository had (analysis ↔ adaptive, through
    imports inside functions), planted back: `analysis.label_states` importing `adaptive`."""
    planted = {**GRAPH, "jaxad.analysis": GRAPH["jaxad.analysis"] | {"jaxad.adaptive"}}
    found = cycle(planted)
    assert found is not None and {"jaxad.analysis", "jaxad.adaptive"} <= set(found)
    assert all(b in planted[a] for a, b in zip(found, found[1:] + found[:1], strict=True))


def test_the_graph_holds_the_imports_that_are_known_to_be_there():
    """The reader finds top-level, function-level, relative, package and script imports (so
    the test above does not pass on a graph that misses edges)."""
    known = {
        ("jaxad.sweep.rounds", "jaxad.analysis.refine"),  # from ..analysis import refine
        ("jaxad.sweep.spec", "jaxad.sweep.adaptive_options"),  # from .adaptive_options
        ("jaxad.sweep.spec", "jaxad"),  # from .. import __version__
        ("jaxad.analysis.lattice", "jaxad.analysis.refine"),
        ("jaxad.analysis.partial_lattice", "jaxad.analysis.refine"),
        ("jaxad.analysis", "jaxad.analysis.lattice"),
        ("jaxad.adaptive", "jaxad.sweep.rounds"),
        ("jaxad.cli", "jaxad.analysis"),  # inside a function
        ("jaxad.analysis.states", "jaxad.simulate"),  # under TYPE_CHECKING
        ("benchmarks/accuracy_cost", "benchmarks/accuracy_report"),  # through sys.path
        ("benchmarks/accuracy_cost", "jaxad.analysis"),
        ("experiments/e2_state_diagram", "experiments/studies"),
        ("tests/test_fidelity", "experiments/fidelity"),
        ("tests/test_checkpoint", "tests/test_sweep"),
        ("tests/test_imports", "jaxad"),
    }
    missing = sorted(edge for edge in known if edge[1] not in GRAPH[edge[0]])
    assert not missing
    assert sum(len(targets) for targets in GRAPH.values()) > 300


def _layer(module):
    """The index in `jaxad.LAYERS` of a module of the package (by its name below `jaxad`), None
    for `jaxad` itself."""
    parts = module.split(".")
    if len(parts) == 1:
        return None
    found = [index for index, layer in enumerate(LAYERS) if parts[1] in layer]
    assert len(found) == 1, f"{module} is in {len(found)} layers of jaxad.LAYERS, not 1"
    return found[0]


def test_every_import_of_the_package_goes_down_its_layers():
    """`jaxad.LAYERS`, bottom to top: a module of jaxad imports only modules of its own layer
    or of the layers below it, and every module of jaxad is in a layer."""
    for module in MODULES:
        if module.startswith(PACKAGE + "."):
            _layer(module)
    upward = [f"{module} (layer {_layer(module)}) imports {target} (layer {_layer(target)})"
              for module, targets in GRAPH.items() if module.startswith(PACKAGE + ".")
              for target in targets if target.startswith(PACKAGE + ".")
              and _layer(target) > _layer(module)]
    assert not upward, upward
    tops = {module.split(".")[1] for module in MODULES if module.startswith(PACKAGE + ".")}
    assert {name for layer in LAYERS for name in layer} == tops


def test_the_package_docstring_states_the_layers():
    """`jaxad/__init__.py`'s docstring names `LAYERS` in their order, so the two cannot
    drift apart."""
    stated = " → ".join(", ".join(f"`{name}`" for name in layer) for layer in LAYERS)
    assert stated in " ".join(jaxad.__doc__.split())
