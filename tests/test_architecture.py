"""The shape of the package: no import cycle, layers that import only downwards, one command
table behind both entry points, a wiring that declares every product, a public API that
imports and documents itself."""

from __future__ import annotations

import ast
import inspect
import pkgutil
import subprocess
import sys
from pathlib import Path

import networkx as nx
import pytest
from pydantic import BaseModel

import geofire
from geofire.stages import ALL_STEPS, STAGES
from geofire.stages.contract import matches
from geofire.workflow.schema import Workflow

PKG = Path(geofire.__file__).parent

#: Top to bottom: a layer may import the layers below it, never those above.
LAYERS = ["geofire.cli", "geofire.workflow", "geofire.stages", "geofire.export", "geofire.routing",
          "geofire.spread", "geofire.roads", "geofire.fire", "geofire.sentinel2"]
#: The geo core every layer builds on; it imports none of the layers.
CORE = ["geofire.config", "geofire.errors", "geofire.grid", "geofire.aoi", "geofire.products", "geofire.layers",
        "geofire.jsonio", "geofire.vectors", "geofire.heap", "geofire.parallel"]


def _modules() -> list[str]:
    return sorted(m.name for m in pkgutil.walk_packages([str(PKG)], prefix="geofire."))


def _module_level_imports(path: Path, module: str) -> set[str]:
    """geofire modules ``module`` imports when it is itself imported: module-level statements
    outside ``if TYPE_CHECKING:`` (imports inside functions run later and cannot cycle)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: set[str] = set()

    def visit(stmts: list[ast.stmt]) -> None:
        for node in stmts:
            if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
                visit(node.orelse)
                continue
            if isinstance(node, ast.Import):
                found.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    parts = package.split(".")
                    base = ".".join(parts[: len(parts) - node.level + 1] + ([base] if base else []))
                found.add(base)
                found.update(f"{base}.{a.name}" for a in node.names)  # `from pkg import module`
            elif isinstance(node, ast.If | ast.Try | ast.With):
                for field in ("body", "orelse", "finalbody", "handlers"):
                    for child in getattr(node, field, []):
                        visit(child.body if isinstance(child, ast.ExceptHandler) else [child])

    visit(tree.body)
    return {m for m in found if m.startswith("geofire")}


def _import_graph() -> nx.DiGraph:
    mods = set(_modules()) | {"geofire"}
    g = nx.DiGraph()
    for mod in mods:
        rel = mod.split(".")[1:]
        path = (PKG.joinpath(*rel, "__init__.py") if PKG.joinpath(*rel).is_dir()
                else PKG.joinpath(*rel[:-1], rel[-1] + ".py") if rel else PKG / "__init__.py")
        g.add_node(mod)
        for dep in _module_level_imports(path, mod):
            if dep in mods and dep != mod:
                g.add_edge(mod, dep)
    return g


def test_module_import_graph_has_no_cycle():
    g = _import_graph()
    assert g.number_of_edges() > 100  # the walker sees the imports
    cycles = list(nx.simple_cycles(g))
    assert not cycles, f"import cycles: {cycles[:5]}"


def test_walker_skips_imports_for_type_checkers(tmp_path):
    a = tmp_path / "a.py"
    a.write_text("from geofire.workflow import runner\nif TYPE_CHECKING:\n    from geofire.cli import main\n")
    found = _module_level_imports(a, "geofire.x")
    assert "geofire.workflow.runner" in found and "geofire.cli" not in found


def test_layers_import_only_downwards():
    grimp = pytest.importorskip("grimp")
    graph = grimp.build_graph("geofire", exclude_type_checking_imports=True)  # lazy imports count too
    illegal = graph.find_illegal_dependencies_for_layers(layers=LAYERS, containers=set())
    assert not illegal, [f"{d.importer} -> {d.imported}" for d in illegal]
    for core in CORE:
        for layer in LAYERS:
            assert not graph.chain_exists(importer=core, imported=layer, as_packages=True), (core, layer)


@pytest.mark.parametrize("order", [
    ["geofire.scenes", "geofire.workflow", "geofire.cli"],
    ["geofire.stages.satellite", "geofire.workflow.runner"],
    ["geofire.workflow.watch", "geofire.scenes.config", "geofire.stages"],
    ["geofire.cli.watch", "geofire.workflow"],
    ["geofire.stages.fire_spread_steps", "geofire.spread"],
])
def test_fresh_interpreter_imports_in_any_order(order):
    code = "import importlib\n" + "".join(f"importlib.import_module({m!r})\n" for m in order)
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_every_module_imports_in_a_fresh_interpreter():
    mods = [m for m in _modules() if not m.endswith("__main__")]
    code = ("import importlib, sys\nbad = []\n"
            f"for m in {mods!r}:\n"
            "    try:\n        importlib.import_module(m)\n"
            "    except Exception as e:\n        bad.append(f'{m}: {e!r}')\n"
            "print('\\n'.join(bad)); sys.exit(1 if bad else 0)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr


def test_both_entry_points_list_the_same_commands():
    def commands(argv: list[str]) -> list[str]:
        out = subprocess.run(argv + ["--help"], capture_output=True, text=True, check=True, timeout=120).stdout
        block = out.split("COMMAND", 2)[-1]
        return [ln.split()[0] for ln in block.splitlines() if ln.startswith("    ") and not ln.startswith("     ")]

    script = Path(sys.executable).with_name("geofire")
    via_module = commands([sys.executable, "-m", "geofire"])
    assert via_module == ["run", "validate", "schema", "info", "synth", "roads", "watch", "schedule"]
    if script.exists():
        assert commands([str(script)]) == via_module


def test_every_stage_section_is_a_workflow_field():
    for stage in STAGES:
        assert stage.section in Workflow.model_fields, stage.section
        annotation = str(Workflow.model_fields[stage.section].annotation)
        assert stage.config.__name__ in annotation, (stage.section, annotation)


def test_every_step_declares_what_it_produces():
    names = [s.name for s in ALL_STEPS]
    assert len(set(names)) == len(names)
    for step in ALL_STEPS:
        assert step.produces, f"step {step.name} declares no products"
        assert isinstance(step.run, str) and callable(step.func), step.name  # resolvable import path


def _bundled_workflows() -> list[Workflow]:
    from geofire.workflow.loader import load_workflow

    root = PKG.parent / "workflows"
    return [load_workflow(p, check_files=False) for p in sorted(root.glob("*.yaml"))]


def test_every_read_product_is_declared_by_some_step():
    """A typo in a product name would make a step read nothing, silently."""
    declared: set[str] = set()
    for wf in _bundled_workflows():
        for step in ALL_STEPS:
            if step.is_enabled(wf):
                declared.update(step.produces_for(wf))
    for step in ALL_STEPS:
        declared.update(step.may_produce)
        declared.update(step.produces_when)
    patterns = tuple(declared)
    for wf in _bundled_workflows():
        for step in ALL_STEPS:
            if step.is_enabled(wf):
                for name in (*step.optional, *step.needs_for(wf)):
                    assert matches(name, patterns), (step.name, name)


def test_public_api_imports_lazily_and_resolves():
    r = subprocess.run([sys.executable, "-c",
                        "import sys, geofire; print('torch' in sys.modules, 'rasterio' in sys.modules)"],
                       capture_output=True, text=True, check=True, timeout=60)
    assert r.stdout.split() == ["False", "False"]
    for name in geofire.__all__:
        assert getattr(geofire, name) is not None, name
    with pytest.raises(AttributeError):
        geofire.no_such_thing  # noqa: B018


def _public_callables() -> list[tuple[str, object]]:
    out = []
    for name in geofire.__all__:
        obj = getattr(geofire, name)
        if name.startswith("__") or not (inspect.isfunction(obj) or inspect.isclass(obj)):
            continue
        if inspect.isclass(obj) and issubclass(obj, Exception):
            continue
        out.append((f"{obj.__module__}.{obj.__qualname__}", obj))
    return out


#: numpydoc checks that must pass on the public API: a docstring, every parameter documented
#: (and none that does not exist), a Returns section where the function returns something.
NUMPYDOC_CHECKS = {"GL08", "PR01", "PR02", "RT01"}


def test_public_api_has_numpy_docstrings():
    validate = pytest.importorskip("numpydoc.validate").validate
    bad = {}
    for qualname, obj in _public_callables():
        if inspect.isclass(obj) and issubclass(obj, BaseModel):
            # a workflow section: its parameters are fields, each described for `geofire schema`
            undocumented = [f for f, info in obj.model_fields.items() if not info.description]
            if undocumented:
                bad[qualname] = [f"fields without a description: {undocumented}"]
            continue
        errors = [f"{code}: {msg}" for code, msg in validate(qualname)["errors"] if code in NUMPYDOC_CHECKS]
        if errors:
            bad[qualname] = errors
    assert not bad, "\n".join(f"{k}: {v}" for k, v in bad.items())
