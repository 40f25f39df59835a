"""The house rules, checked over the source tree (no kernels run here).

* No private name crosses a module boundary in product code (``relvis_warp/``, ``kernels/``) or in
  ``benchmarks/`` and ``examples/``: no ``from .x import _y`` and no ``module._y`` on another module. A private
  *module* (``relvis_warp._arrays``, ``relvis_warp._validate``) is private to the package, as Warp's ``warp._src``
  is: modules inside the package import its public names; code outside the package does not import it at all.
* No import cycle between the package's modules, counting imports inside functions too.
* Every kernel module registers its kernels one way: one ``KERNELS = KernelTable(...)`` and no module-level
  ``@wp.kernel``.
* No package attribute shadows a submodule of the same name (``import relvis_warp.corners`` gives the module).
* Every public module of the package defines ``__all__``; every public function and class in it, and every public
  method of those classes, has a docstring with ``Args:`` (when it takes parameters), ``Returns:``/``Yields:``
  (when it returns a value) and ``Raises:``.
* Product docstrings and comments speak of the product: no issue numbers.
* The README's Layout names every module, and names no module that is gone.
"""

from __future__ import annotations

import ast
import dataclasses
import importlib
import inspect
import pkgutil
import re
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _package_files() -> dict[str, Path]:
    """Module name -> file for the installed layout (``kernels/`` is ``relvis_warp.kernels``)."""
    found = {}
    for base, prefix in ((ROOT / "relvis_warp", "relvis_warp"), (ROOT / "kernels", "relvis_warp.kernels")):
        for path in sorted(base.rglob("*.py")):
            rel = path.relative_to(base)
            if rel.parts[0] == "kernels" and prefix == "relvis_warp":
                continue  # a development symlink to kernels/, counted once under its own name
            parts = [prefix, *rel.with_suffix("").parts]
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join(parts)] = path
    return found


MODULES = _package_files()
PACKAGES = {name for name, path in MODULES.items() if path.name == "__init__.py"}
OUTSIDE = sorted([*(ROOT / "benchmarks").rglob("*.py"), *(ROOT / "examples").rglob("*.py")])


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _resolve(module: str | None, level: int, here: str) -> str:
    """The absolute module an ``ImportFrom`` names, seen from module ``here``."""
    if level == 0:
        return module or ""
    package = here if here in PACKAGES else here.rpartition(".")[0]
    for _ in range(level - 1):
        package = package.rpartition(".")[0]
    return f"{package}.{module}" if module else package


def _has_private_part(module: str) -> bool:
    return any(_private(p) for p in module.split("."))


def _crossings(path: Path, here: str | None) -> list[str]:
    """Private names this file takes from other modules; ``here`` is its module name (None: outside the package)."""
    tree = ast.parse(path.read_text(), str(path))
    inside = here is not None
    bad, modules = [], {}

    def project(name: str) -> bool:
        return name == "relvis_warp" or name.startswith("relvis_warp.")

    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            base = _resolve(node.module, node.level, here or "")
            if not project(base):
                continue
            if not inside and _has_private_part(base):
                bad.append(f"{path.name}:{node.lineno} imports from private module {base}")
            for alias in node.names:
                target = f"{base}.{alias.name}"
                if target in MODULES:
                    modules[alias.asname or alias.name] = target
                if _private(alias.name) and not (inside and target in MODULES):
                    bad.append(f"{path.name}:{node.lineno} imports {alias.name} from {base}")
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if project(alias.name):
                    if not inside and _has_private_part(alias.name):
                        bad.append(f"{path.name}:{node.lineno} imports private module {alias.name}")
                    if alias.asname:
                        modules[alias.asname] = alias.name
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in modules
                and _private(node.attr)):
            target = f"{modules[node.value.id]}.{node.attr}"
            if not (inside and target in MODULES):
                bad.append(f"{path.name}:{node.lineno} uses {node.value.id}.{node.attr} ({modules[node.value.id]})")
    return bad


@pytest.mark.parametrize("name", sorted(MODULES))
def test_no_private_name_crosses_a_module(name):
    assert _crossings(MODULES[name], name) == []


@pytest.mark.parametrize("path", OUTSIDE, ids=lambda p: str(p.relative_to(ROOT)))
def test_benchmarks_and_examples_use_public_names(path):
    assert _crossings(path, None) == []


def _imports(name: str) -> set[str]:
    """The package modules ``name`` imports anywhere in its body, except under ``if TYPE_CHECKING:``."""
    tree = ast.parse(MODULES[name].read_text())
    skip = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            skip.update(id(n) for n in ast.walk(node))
    out = set()
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.ImportFrom):
            base = _resolve(node.module, node.level, name)
            for alias in node.names:
                target = f"{base}.{alias.name}"
                out.add(target if target in MODULES else base)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return {m for m in out if m in MODULES and m != name}


def test_no_import_cycle():
    graph = {name: _imports(name) for name in MODULES}
    index, low, stack, on, cycles = {}, {}, [], set(), []

    def visit(v):  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            scc = []
            while True:
                w = stack.pop()
                on.discard(w)
                scc.append(w)
                if w == v:
                    break
            if len(scc) > 1:
                cycles.append(sorted(scc))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    assert cycles == []


@pytest.mark.parametrize("name", sorted(n for n in MODULES if n.startswith("relvis_warp.kernels.")
                                        and n.rpartition(".")[2] not in ("registry", "common", "swar")
                                        and not n.rpartition(".")[2].startswith("func_")))  # device functions only
def test_kernel_modules_register_one_way(name):
    tree = ast.parse(MODULES[name].read_text())
    def is_kernel(d):  # @wp.kernel or @wp.kernel(...)
        return ast.unparse(d.func if isinstance(d, ast.Call) else d).endswith("kernel")

    top_kernels = [n.name for n in tree.body
                   if isinstance(n, ast.FunctionDef) and any(map(is_kernel, n.decorator_list))]
    tables = [n for n in tree.body if isinstance(n, ast.Assign) and any(
        isinstance(t, ast.Name) and t.id == "KERNELS" for t in n.targets)]
    assert top_kernels == [], "module-level @wp.kernel: register it in _build"
    assert len(tables) == 1 and "KernelTable" in ast.unparse(tables[0].value)


@pytest.mark.parametrize("package", sorted(PACKAGES))
def test_no_attribute_shadows_a_submodule(package):
    pkg = importlib.import_module(package)
    for info in pkgutil.iter_modules(pkg.__path__):
        if info.name == "__main__":
            continue  # running it is its job
        sub = importlib.import_module(f"{package}.{info.name}")
        assert getattr(pkg, info.name) is sub, f"{package}.{info.name} is not the submodule"


PUBLIC = sorted(n for n in MODULES if not _has_private_part(n) and not n.startswith("relvis_warp.kernels")
                and not n.endswith(".__main__"))


def _returns_value(fn) -> tuple[bool, bool]:
    """(returns a value, yields) from the function's own body."""
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(fn)))
    except (OSError, TypeError, SyntaxError):
        return True, False
    body = tree.body[0]
    returns = yields = False
    todo = list(ast.iter_child_nodes(body))
    while todo:
        node = todo.pop()
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda, ast.ClassDef)):
            continue  # nested scopes return for themselves
        if isinstance(node, ast.Return) and node.value is not None and not (
                isinstance(node.value, ast.Constant) and node.value.value is None):
            returns = True
        if isinstance(node, (ast.Yield, ast.YieldFrom)):
            yields = True
        todo.extend(ast.iter_child_nodes(node))
    return returns, yields


def _missing(fn, doc: str | None, *, method: bool) -> list[str]:
    doc = doc or ""
    if not doc.strip():
        return ["docstring"]
    params = [p for i, p in enumerate(inspect.signature(fn).parameters.values()) if not (method and i == 0)]
    returns, yields = _returns_value(fn)
    out = []
    if params and "Args:" not in doc:
        out.append("Args:")
    if yields and "Yields:" not in doc:
        out.append("Yields:")
    if returns and not yields and "Returns:" not in doc:
        out.append("Returns:")
    if "Raises:" not in doc:
        out.append("Raises:")
    return out


def _class_problems(cls) -> dict[str, list[str]]:
    problems = {}
    if issubclass(cls, BaseException):
        return {} if (cls.__doc__ or "").strip() else {cls.__name__: ["docstring"]}
    if dataclasses.is_dataclass(cls) and "__init__" not in cls.__dict__:
        doc = cls.__doc__ or ""
        if dataclasses.fields(cls) and "Attributes:" not in doc and "Args:" not in doc:
            problems[cls.__name__] = ["Attributes:"]
    elif "__init__" in cls.__dict__:
        got = _missing(cls.__init__, cls.__doc__, method=True)
        got = [m for m in got if m not in ("Returns:", "Yields:")]
        if got:
            problems[cls.__name__] = got
    for attr, value in cls.__dict__.items():
        if attr.startswith("_") or not inspect.isfunction(value):
            continue
        got = _missing(value, inspect.getdoc(getattr(cls, attr)), method=True)  # an override may inherit its doc
        if got:
            problems[f"{cls.__name__}.{attr}"] = got
    return problems


@pytest.mark.parametrize("name", PUBLIC)
def test_public_docstrings_have_args_returns_raises(name):
    mod = importlib.import_module(name)
    assert hasattr(mod, "__all__"), f"{name} has no __all__"
    problems = {}
    for attr in mod.__all__:
        obj = getattr(mod, attr)
        home = getattr(obj, "__module__", None)
        if home != name and home in PUBLIC:
            continue  # re-exported from a public module: checked there
        if inspect.isclass(obj):
            problems.update(_class_problems(obj))
        elif inspect.isfunction(obj):
            got = _missing(obj, obj.__doc__, method=False)
            if got:
                problems[attr] = got
    assert problems == {}


ISSUE = re.compile(r"\bissues?\s+#?\d+", re.IGNORECASE)


@pytest.mark.parametrize("name", sorted(MODULES))
def test_product_text_cites_no_issue_numbers(name):
    hits = [f"{i}: {line.strip()}" for i, line in enumerate(MODULES[name].read_text().splitlines(), 1)
            if ISSUE.search(line)]
    assert hits == []


def _layout() -> str:
    text = (ROOT / "README.md").read_text()
    m = re.search(r"^## Layout\n.*?^```\n(.*?)\n```", text, re.S | re.M)
    assert m, "README.md has no Layout block"
    return m.group(1)


def test_readme_layout_names_every_module():
    block = _layout()
    names = {p.split("/")[-1] for p in re.findall(r"[\w/]+\.py\b", block)}
    first = {line.split()[0] for line in block.splitlines() if line.strip()}  # one line a module: its name first
    missing = sorted(str(p.relative_to(ROOT)) for p in MODULES.values()
                     if p.name != "__init__.py" and p.name not in first)
    assert missing == []
    for package in PACKAGES - {"relvis_warp", "relvis_warp.kernels"}:
        assert f"{package.rpartition('.')[2]}/" in first, f"{package} is not in the Layout"
    files = {p.name for p in ROOT.rglob("*.py") if ".git" not in p.parts}
    assert sorted(names - files) == [], "the Layout names modules that do not exist"


def test_every_package_is_in_the_distribution():
    tomllib = pytest.importorskip("tomllib")
    setup = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert sorted(PACKAGES - set(setup["packages"])) == [], "a subpackage a plain (non-editable) install would miss"
