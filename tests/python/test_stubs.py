"""The type stubs of the compiled module (``python/metarl/_core.pyi``) against the module
itself: every public name is declared, nothing is declared that does not exist, and every
function and method has the parameters (names, order, which have defaults) the extension
has. A stand-in for ``stubtest``, in plain Python (mypy is not a dependency)."""

import ast
import inspect
import pathlib

import metarl
from metarl import _core

STUB = pathlib.Path(metarl.__file__).with_name("_core.pyi")


def stub_tree():
    return ast.parse(STUB.read_text())


def stub_names(tree):
    out = {}
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            out[node.name] = node
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            out[node.target.id] = node
    return {k: v for k, v in out.items() if not k.startswith("_") or k == "__version__"}


def public(obj):
    return {n for n in dir(obj) if not n.startswith("_")}


def stub_params(fn: ast.FunctionDef, method: bool):
    """``(name, has_default, default or None)`` of a stub function, ``self``/``cls`` left out."""
    args = fn.args.args[1:] if method else fn.args.args
    defaults = [None] * (len(args) - len(fn.args.defaults)) + list(fn.args.defaults)
    out = []
    for a, d in zip(args, defaults):
        value = None
        if d is not None and not (isinstance(d, ast.Constant) and d.value is Ellipsis):
            value = ast.literal_eval(d)
        out.append((a.arg, d is not None, value))
    return out


def runtime_params(obj):
    sig = inspect.signature(obj)
    out = []
    for p in sig.parameters.values():
        if p.name in ("self", "cls", "$self", "$cls"):
            continue
        has = p.default is not inspect.Parameter.empty
        out.append((p.name, has, p.default if has else None))
    return out


def same_params(stub, runtime, where):
    assert [(n, h) for n, h, _ in stub] == [(n, h) for n, h, _ in runtime], where
    for (n, _, sv), (_, _, rv) in zip(stub, runtime):
        # A stub default of `...` stands for a default the stub does not spell out.
        if sv is not None and rv is not None and rv is not Ellipsis:
            assert sv == rv, f"{where}: default of `{n}`"


def test_every_public_name_of_the_module_is_in_the_stub_and_nothing_else():
    declared = stub_names(stub_tree())
    assert set(declared) == public(_core) | {"__version__"}


def test_functions_have_the_stub_signatures():
    for name, node in stub_names(stub_tree()).items():
        if isinstance(node, ast.FunctionDef):
            same_params(stub_params(node, False), runtime_params(getattr(_core, name)), name)


def test_classes_have_the_stub_methods_properties_and_constructors():
    for name, node in stub_names(stub_tree()).items():
        if not isinstance(node, ast.ClassDef):
            continue
        cls = getattr(_core, name)
        members = {m.name: m for m in node.body if isinstance(m, ast.FunctionDef)}
        assert set(members) - {"__new__"} == public(cls), name
        for m, fn in members.items():
            where = f"{name}.{m}"
            is_property = any(isinstance(d, ast.Name) and d.id == "property" for d in fn.decorator_list)
            if m == "__new__":
                same_params(stub_params(fn, True), runtime_params(cls), where)
            elif is_property:
                assert inspect.isgetsetdescriptor(inspect.getattr_static(cls, m)), where
            else:
                same_params(stub_params(fn, True), runtime_params(getattr(cls, m)), where)
        if "__new__" not in members:
            # Handles the extension hands out: Python cannot build them.
            try:
                cls()
            except TypeError:
                pass
            else:
                raise AssertionError(f"{name} has a constructor the stub does not declare")


def test_the_package_ships_the_stub_and_the_typed_marker():
    here = STUB.parent
    assert (here / "py.typed").is_file()
    # maturin packs python/metarl as it is (pyproject's python-source), so both files are in
    # the wheel and in `maturin develop`'s editable install.
    pyproject = (pathlib.Path(__file__).resolve().parents[2] / "pyproject.toml").read_text()
    assert 'python-source = "python"' in pyproject and 'module-name = "metarl._core"' in pyproject
