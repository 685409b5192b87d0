"""Tests of the codebase itself (style habit 10): what every module and document must hold to.

- every public function, class and method in mill_ident has a docstring;
- public functions and settings refuse an unknown keyword, and configs an unknown key;
- every subcommand answers --help;
- the private numba kernels are imported only inside mill_ident/model;
- the repository is self-contained: nothing refers to a folder beside it, every path and link the
  documentation gives exists, and the worked example of docs/api.md runs as written.
"""

from __future__ import annotations

import ast
import importlib
import inspect
import json
import pkgutil
import re
import textwrap
import tomllib
import types
from pathlib import Path

import click
import pytest
from click.testing import CliRunner

import mill_ident
from mill_ident.cli import main
from mill_ident.errors import MillIdentError

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "mill_ident"
DOCS = REPO / "docs"


def _public_modules() -> list:
    """Every module of mill_ident whose dotted name has no part starting with '_'.

    A module that fails to import is reported as a test failure naming it.
    """
    names = ["mill_ident"] + [m.name for m in pkgutil.walk_packages(mill_ident.__path__, "mill_ident.",
                                                                    onerror=lambda name: None)]
    modules, broken = [], []
    for name in sorted(names):
        if any(part.startswith("_") for part in name.split(".")):
            continue
        try:
            modules.append(importlib.import_module(name))
        except Exception as exc:  # noqa: BLE001 - every import problem is reported the same way
            broken.append(f"{name}: {type(exc).__name__}: {exc}")
    assert not broken, "modules that do not import:\n  " + "\n  ".join(broken)
    return modules


def _public_members(module):
    """(qualified name, object) of the public functions and classes defined in ``module``."""
    for name, obj in vars(module).items():
        if name.startswith("_") or getattr(obj, "__module__", None) != module.__name__:
            continue
        if inspect.isfunction(obj) or inspect.isclass(obj):
            yield f"{module.__name__}.{name}", obj


def _public_methods(cls):
    """(name, function) of the public methods defined in the class body itself (not inherited)."""
    fields = getattr(cls, "__dataclass_fields__", {})
    for name, attr in vars(cls).items():
        if name.startswith("_") or name in fields:  # a dataclass field holding a function is data
            continue
        if isinstance(attr, (staticmethod, classmethod)):
            attr = attr.__func__
        if inspect.isfunction(attr):
            yield name, attr


# --- documentation of the code --------------------------------------------------------------


def test_every_public_function_class_and_method_has_a_docstring():
    missing = []
    for module in _public_modules():
        if not (module.__doc__ or "").strip():
            missing.append(f"{module.__name__} (module)")
        for qualname, obj in _public_members(module):
            if not (obj.__doc__ or "").strip() or (inspect.isclass(obj) and obj.__doc__ == _dataclass_doc(obj)):
                missing.append(qualname)
            if inspect.isclass(obj):
                missing += [f"{qualname}.{name}" for name, fn in _public_methods(obj) if not (fn.__doc__ or "").strip()]
    assert not missing, f"{len(missing)} public names without a docstring:\n  " + "\n  ".join(missing)


def _dataclass_doc(cls) -> str | None:
    """The docstring dataclasses invents for an undocumented class ('Name(field: type, ...)')."""
    try:
        return cls.__name__ + str(inspect.signature(cls)).replace(" -> None", "")
    except (TypeError, ValueError):
        return None


def test_the_package_exports_what_a_notebook_needs():
    exported = set(mill_ident.__all__)
    needed = {"__version__", "load_campaign", "fit", "FitConfig", "write_fit", "validate_campaign",
              "write_validation", "simulate_open_loop", "simulate_closed_loop", "make_campaign", "preset",
              "write_report", "Params", "MotorParams", "RippleParams", "FrictionParams", "load_params",
              "MillIdentError"}
    assert needed <= exported, sorted(needed - exported)
    unresolved = [name for name in mill_ident.__all__ if name != "__version__" and not hasattr(mill_ident, name)]
    assert not unresolved
    assert all((getattr(mill_ident, n).__doc__ or "").strip() for n in exported - {"__version__"})
    assert set(dir(mill_ident)) >= exported
    with pytest.raises(AttributeError, match="no_such_name"):
        getattr(mill_ident, "no_such_name")


def test_the_function_fit_and_the_subpackage_identify_keep_their_names():
    """``mill_ident.fit`` is the pipeline's function and ``mill_ident.identify`` the subpackage,
    whichever is loaded first (no module-class trick: the names differ)."""
    import mill_ident.identify.pipeline as pipeline

    assert mill_ident.fit is pipeline.fit
    assert mill_ident.identify is importlib.import_module("mill_ident.identify")
    assert "identify" not in mill_ident.__all__
    assert type(mill_ident) is types.ModuleType


def test_init_holds_only_the_public_names_and_the_version():
    """mill_ident/__init__.py defines nothing but the lazy export table, its two hooks and __version__."""
    tree = ast.parse((PACKAGE / "__init__.py").read_text(encoding="utf-8"))
    defined = set()
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            defined.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            defined |= {t.id for t in targets if isinstance(t, ast.Name)}
    assert defined <= {"__version__", "__all__", "_SOURCES", "__getattr__", "__dir__"}, defined


# --- unknown keywords and keys raise ------------------------------------------------------


def _call_with_bogus_keyword(func):
    params = inspect.signature(func).parameters.values()
    positional = [None for p in params if p.default is p.empty
                  and p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    keywords = {p.name: None for p in params if p.default is p.empty and p.kind is p.KEYWORD_ONLY}
    return func(*positional, **keywords, bogus_keyword=1)


KEYWORD_SAMPLE = ("load_campaign", "fit", "write_fit", "validate_campaign", "write_validation",
                  "simulate_open_loop", "simulate_closed_loop", "make_campaign", "preset", "write_report",
                  "load_params", "run_batch", "FitConfig", "ValidateSettings", "LoopSettings", "TwinConfig",
                  "MotorParams", "FrictionParams", "Params")


@pytest.mark.parametrize("name", KEYWORD_SAMPLE)
def test_an_unknown_keyword_is_a_type_error(name):
    func = getattr(mill_ident, name)
    kinds = [p.kind for p in inspect.signature(func).parameters.values()]
    assert inspect.Parameter.VAR_KEYWORD not in kinds, f"{name} takes **kwargs: an unknown keyword would pass"
    with pytest.raises(TypeError, match="bogus_keyword"):
        _call_with_bogus_keyword(func)


def test_no_public_function_swallows_unknown_keywords():
    """A public function with **kwargs must pass them on; list those that take them, to be looked at."""
    takes_kwargs = []
    for module in _public_modules():
        for qualname, obj in _public_members(module):
            functions = [(qualname, obj)] if inspect.isfunction(obj) else \
                [(f"{qualname}.{n}", f) for n, f in _public_methods(obj)]
            for fname, fn in functions:
                try:
                    params = inspect.signature(fn).parameters.values()
                except (TypeError, ValueError):
                    continue
                if any(p.kind is p.VAR_KEYWORD for p in params) and not _passes_kwargs_on(fn):
                    takes_kwargs.append(fname)
    assert not takes_kwargs, "public functions that take **kwargs without passing them on:\n  " + \
        "\n  ".join(takes_kwargs)


def _passes_kwargs_on(fn) -> bool:
    """True when the function's body forwards its ``**name`` to a call (``f(**name)``)."""
    try:
        node = ast.parse(textwrap.dedent(inspect.getsource(fn))).body[0]
    except (OSError, TypeError, SyntaxError, IndexError):
        return True
    if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) or node.args.kwarg is None:
        return True
    name = node.args.kwarg.arg
    return any(isinstance(k, ast.keyword) and k.arg is None and isinstance(k.value, ast.Name) and k.value.id == name
               for k in ast.walk(node))


STAGE_TABLES = ("ripple", "rigid", "static", "dynamic")


@pytest.mark.parametrize("mapping, named", [
    ({"bogus_key": 1}, "bogus_key"),
    ({"dynamik": {}}, "dynamik"),
    *[({stage: {"bogus_setting": 1}}, "bogus_setting") for stage in STAGE_TABLES],
    ({"static": {"swarm": {"bogus_setting": 1}}}, "bogus_setting"),
    ({"dynamic": {"swarm": {"n_particles": 0}}}, "n_particles"),
])
def test_an_unknown_config_key_is_an_error_naming_it(mapping, named):
    with pytest.raises(MillIdentError, match=named):
        mill_ident.FitConfig.from_mapping(mapping, source="fit.toml")


def test_an_unknown_validate_or_batch_key_is_an_error_naming_it(tmp_path):
    from mill_ident.batch import load_batch_config, validate_settings_from

    with pytest.raises(MillIdentError, match="bogus_setting"):
        validate_settings_from({"bogus_setting": 1.0})
    config = tmp_path / "batch.toml"
    config.write_text("[validate]\nkinds = ['step']\n[static]\nbogus_setting = 1\n", encoding="utf-8")
    with pytest.raises(MillIdentError, match="bogus_setting"):
        load_batch_config(config)


def test_the_config_example_in_the_cli_docs_is_accepted():
    blocks = re.findall(r"```toml\n(.*?)```", (DOCS / "cli.md").read_text(encoding="utf-8"), flags=re.S)
    assert blocks, "docs/cli.md has no ```toml example of a fit config"
    config = mill_ident.FitConfig.from_mapping(tomllib.loads(blocks[0]), source="docs/cli.md")
    assert config.seed == 3 and config.rigid.cutoff_hz == 100.0 and config.static.swarm.n_particles == 20


# --- the command line ---------------------------------------------------------------------


def _commands(group: click.Group, ctx: click.Context, prefix=()):
    for name in group.list_commands(ctx):
        command = group.get_command(ctx, name)
        yield prefix + (name,), command
        if isinstance(command, click.Group):
            yield from _commands(command, click.Context(command, parent=ctx, info_name=name), prefix + (name,))


def _all_commands():
    return list(_commands(main, click.Context(main, info_name="mill-ident")))


def test_every_subcommand_has_help():
    commands = _all_commands()
    assert {path[0] for path, _ in commands} >= {"inspect", "simulate", "fit", "validate", "report", "batch"}
    failures = []
    for path, command in commands:
        result = CliRunner().invoke(main, [*path, "--help"])
        if result.exit_code != 0 or "Usage:" not in result.output or not (command.help or "").strip():
            failures.append(f"{' '.join(path)}: exit {result.exit_code}\n{result.output}")
    assert not failures, "\n".join(failures)


def test_every_subcommand_is_documented_in_the_cli_docs():
    text = (DOCS / "cli.md").read_text(encoding="utf-8")
    undocumented = []
    for path, command in _all_commands():
        if f"## {' '.join(path)}" not in text:
            undocumented.append(" ".join(path))
        for param in command.params:
            for opt in getattr(param, "opts", []):
                if opt.startswith("--") and opt != "--help" and f"`{opt}" not in text:
                    undocumented.append(f"{' '.join(path)} {opt}")
    assert not undocumented, f"docs/cli.md does not describe: {', '.join(undocumented)}"


# --- private kernels ----------------------------------------------------------------------

PRIVATE_KERNEL = re.compile(r"^mill_ident\.model\._\w*kernels?\w*$")


def _imported_modules(source: str, module: str, *, is_package: bool = False) -> set[str]:
    """Absolute names of every module that ``source`` (the module ``module``) imports.

    ``from a import b`` counts both a and a.b; relative imports are resolved against ``module``;
    ``importlib.import_module("...")`` with a literal name counts too.
    """
    package = module if is_package else module.rsplit(".", 1)[0]
    out = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                anchor = ".".join(parts[:len(parts) - node.level + 1])
                base = f"{anchor}.{base}" if base else anchor
            out.add(base)
            out |= {f"{base}.{alias.name}" for alias in node.names}
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", "")) == "import_module":
            out |= {a.value for a in node.args if isinstance(a, ast.Constant) and isinstance(a.value, str)}
    return out


def _module_name(path: Path) -> str:
    parts = path.relative_to(REPO).with_suffix("").parts
    return ".".join(parts[:-1] if path.name == "__init__.py" else parts)


def test_private_kernels_are_imported_only_inside_model():
    kernels = sorted(p.stem for p in (PACKAGE / "model").glob("_*kernel*.py"))
    assert kernels, "no private kernel module found in mill_ident/model"
    offenders = []
    for path in sorted(PACKAGE.rglob("*.py")):
        if path.parent == PACKAGE / "model":
            continue
        imported = _imported_modules(path.read_text(encoding="utf-8"), _module_name(path),
                                     is_package=path.name == "__init__.py")
        hits = sorted(m for m in imported if PRIVATE_KERNEL.match(m))
        if hits:
            offenders.append(f"{path.relative_to(REPO)} imports {', '.join(hits)}")
    assert not offenders, "only mill_ident/model may import its private kernels:\n  " + "\n  ".join(offenders)


def test_the_import_scan_resolves_every_form_of_import():
    """The scan above must see relative, absolute and importlib imports (so that it can fail)."""
    source = ("from ..model import _kernels\nfrom ..model._swarm_kernels import swarm\n"
              "import mill_ident.model._plant_kernels\nfrom . import pso\n"
              "importlib.import_module('mill_ident.model._closed_loop_kernels')\n")
    imported = _imported_modules(source, "mill_ident.identify.dynamic")
    assert {m for m in imported if PRIVATE_KERNEL.match(m)} == {
        "mill_ident.model._kernels", "mill_ident.model._swarm_kernels", "mill_ident.model._plant_kernels",
        "mill_ident.model._closed_loop_kernels"}
    assert "mill_ident.identify.pso" in imported
    assert "mill_ident.model._kernels" in _imported_modules("from .model import _kernels\n", "mill_ident",
                                                            is_package=True)


# --- a self-contained repository ----------------------------------------------------------

#: Built from pieces so that this file does not match itself.
OUTSIDE = ("../" + "shared", "shared" + "/spec", "shared" + "/data", "/work/" + "shared")
SKIP_DIRS = {".git", "__pycache__", ".pytest_cache", ".hypothesis", ".benchmarks", "out", "build", ".venv"}
BINARY = {".h5", ".hdf5", ".mat", ".pdf", ".png", ".jpg", ".nbi", ".nbc", ".pyc", ".parquet", ".tdms", ".gz"}


def _repository_text_files():
    for path in sorted(REPO.rglob("*")):
        rel = path.relative_to(REPO)
        if (path.is_dir() or any(part in SKIP_DIRS or part.endswith(".egg-info") for part in rel.parts)
                or path.suffix.lower() in BINARY):
            continue
        try:
            yield rel, path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue


def test_nothing_refers_to_a_folder_beside_the_repository():
    offenders = [f"{rel}:{i}: {line.strip()}" for rel, text in _repository_text_files()
                 for i, line in enumerate(text.splitlines(), 1) if any(n in line for n in OUTSIDE)]
    assert not offenders, "the repository must stand alone:\n  " + "\n  ".join(offenders)


def _documents():
    return [REPO / "README.md", *sorted(DOCS.glob("*.md")), REPO / "datasets" / "EMPS" / "PROVENANCE.md"]


def test_every_link_and_path_in_the_documentation_exists():
    broken = []
    for doc in _documents():
        text = doc.read_text(encoding="utf-8")
        for target in re.findall(r"\]\(([^)\s]+)\)", text):
            if re.match(r"[a-z]+://", target) or target.startswith("#"):
                continue
            if not (doc.parent / target.split("#")[0]).exists():
                broken.append(f"{doc.relative_to(REPO)}: link {target}")
        for path in set(re.findall(r"`((?:mill_ident|tests|docs|datasets|experiments|reports)/[\w./-]*)`", text)):
            if "*" in path or "<" in path:
                continue
            if not (REPO / path.rstrip("/")).exists():
                broken.append(f"{doc.relative_to(REPO)}: path {path}")
    assert not broken, "\n".join(broken)


def _public_names() -> set[str]:
    names = set()
    for module in _public_modules():
        for qualname, obj in _public_members(module):
            names.add(qualname.rsplit(".", 1)[1])
            if inspect.isclass(obj):
                names |= {f"{obj.__name__}.{n}" for n, _ in _public_methods(obj)}
    return names | set(mill_ident.__all__)


def _table_column(text: str, header: str) -> list[str]:
    """The cells under ``header`` of every markdown table in ``text`` that has that column."""
    cells, column = [], None
    for line in text.splitlines():
        if not line.startswith("|"):
            column = None
            continue
        row = [c.strip() for c in line.strip().strip("|").split("|")]
        if column is None:
            column = row.index(header) if header in row else -1
        elif column >= 0 and not set("".join(row)) <= set("-: "):
            cells.append(row[column])
    return cells


def test_every_entry_point_named_in_the_stage_map_exists():
    """docs/stages.md: the functions and classes in its 'entry point' columns are real public names."""
    cells = _table_column((DOCS / "stages.md").read_text(encoding="utf-8"), "entry point")
    assert len(cells) >= 15, cells
    known = _public_names()
    named = [name for cell in cells for name in re.findall(r"`([A-Za-z_][\w.]*)`", cell) if name != "mill-ident"]
    missing = sorted({name for name in named if name not in known})
    assert not missing, f"docs/stages.md names entry points that do not exist: {', '.join(missing)}"


def test_the_api_docs_worked_example_runs(tmp_path, monkeypatch):
    """docs/api.md's python blocks, run in order from a folder that sees the shipped datasets."""
    blocks = re.findall(r"```python\n(.*?)```", (DOCS / "api.md").read_text(encoding="utf-8"), flags=re.S)
    assert blocks, "docs/api.md has no ```python example"
    (tmp_path / "datasets").symlink_to(REPO / "datasets", target_is_directory=True)
    monkeypatch.chdir(tmp_path)
    namespace: dict = {"__name__": "api_example"}
    exec(compile("\n".join(blocks), str(DOCS / "api.md"), "exec"), namespace)
    from golden_compare import machine_signature, tolerance

    golden = json.loads((REPO / "tests" / "golden" / "thesis-x" / "params.json").read_text(encoding="utf-8"))
    written = json.loads((tmp_path / "out" / "thesis-x" / "params.json").read_text(encoding="utf-8"))
    portable = machine_signature(golden) != machine_signature(written)  # another machine: test_golden's rule
    fitted = namespace["fit"].params
    for section, name in (("motor", "K"), ("friction", "sigma0")):
        kind, tol = tolerance(f"{section}.{name}", portable)
        assert kind == "rel" and getattr(getattr(fitted, section), name) == pytest.approx(golden[section][name], rel=tol)
    for name in ("params.json", "fit.h5", "validate.json", "validate.h5", "report.html", "report.pdf"):
        assert (tmp_path / "out" / "thesis-x" / name).is_file(), name
    assert (tmp_path / "out" / "twin" / "axis.truth.json").is_file()
    assert not (tmp_path / "datasets" / "thesis-x" / "params.json").exists()  # nothing written into the campaign
