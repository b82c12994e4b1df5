"""The layers' boundaries: no module reads another module's private names.

Every module under `lakejax/`, `experiments/`, `benchmarks/` and `tests/` is parsed with `ast`. A
name `_x` (one leading underscore, not a dunder) of a module or package `M` may be used only by
`M` itself or, for a package, by the modules inside it: `lakejax._src` serves `lakejax`'s own
modules, `lakejax.runner._train` serves `lakejax.runner` alone. The tests may import from
`lakejax._src`, by the public names of its modules. Uses counted: `from M import _x`,
`import M._x`, attribute chains `M._x` from a name bound to a module by an import, and
`setattr` / `monkeypatch.setattr` / `mock.patch.object` of a module with the string `"_x"`.
The few white-box tests that read a module's internals on purpose are listed, with the reason.

Also here: `run_experiment` takes exactly the options of `RunConfig`, with its defaults, so the
two cannot drift apart, and `RunConfig` checks them when it is made.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import os

import numpy as np
import pytest

import lakejax
from lakejax import driver

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FOLDERS = ("lakejax", "experiments", "benchmarks", "tests")
# White-box tests that read a module's internals on purpose, with the reason: module -> owners.
WHITE_BOX = {
    # The betting sequence's capital factors must stay positive: checked on its bet helpers,
    # which `lakejax.stats` does not export.
    "tests.test_sequential": {"lakejax.stats.sequential"},
}
# `tests/` is not a package: its helpers are imported by their bare names.
TEST_HELPERS = {name[:-3] for name in os.listdir(os.path.join(ROOT, "tests"))
                if name.endswith(".py")}


def _is_private(name: str) -> bool:
  return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _modules() -> dict[str, tuple[str, bool]]:
  """Dotted module name -> (file path, whether it is a package)."""
  found = {}
  for folder in FOLDERS:
    for dirpath, dirnames, filenames in os.walk(os.path.join(ROOT, folder)):
      dirnames[:] = [d for d in dirnames if d != "__pycache__"]
      for filename in filenames:
        if not filename.endswith(".py"):
          continue
        parts = os.path.relpath(os.path.join(dirpath, filename), ROOT)[:-3].split(os.sep)
        package = parts[-1] == "__init__"
        if package:
          parts = parts[:-1]
        found[".".join(parts)] = (os.path.join(dirpath, filename), package)
  return found


MODULES = _modules()


def _full_name(name: str, importer: str) -> str:
  """The dotted name an import of `name` from the module `importer` refers to."""
  if importer.startswith("tests.") and name.split(".")[0] in TEST_HELPERS:
    return "tests." + name
  return name


def _allowed(owner: str, user: str) -> bool:
  """Whether module `user` may use the private names of module `owner`."""
  if user == owner or owner in WHITE_BOX.get(user, ()):
    return True
  return MODULES.get(owner, ("", False))[1] and user.startswith(owner + ".")


def _check_chain(owner: str, attrs: list[str], user: str, where: str, errors: list[str]):
  """Follows `owner.attrs[0].attrs[1]...` while it names modules; records a private use."""
  for attr in attrs:
    if owner not in MODULES:
      return  # an object's attribute (a NamedTuple's `_replace`, ...), not a module's
    if _is_private(attr):
      exempt = user.startswith("tests.") and owner == "lakejax" and attr == "_src"
      if not exempt and not _allowed(owner, user):
        errors.append(f"{where}: {user} uses {owner}.{attr}")
      if not exempt:
        return
    owner = f"{owner}.{attr}"


def _chain(node: ast.AST) -> tuple[str, list[str]] | None:
  """`(base name, [attr, ...])` of `base.attr1.attr2`, or None."""
  attrs = []
  while isinstance(node, ast.Attribute):
    attrs.append(node.attr)
    node = node.value
  if isinstance(node, ast.Name):
    return node.id, attrs[::-1]
  return None


def _private_uses(user: str, path: str) -> list[str]:
  with open(path, encoding="utf-8") as f:
    tree = ast.parse(f.read(), filename=path)
  package = user if MODULES[user][1] else user.rpartition(".")[0]
  bound = {}  # local name -> dotted name it was imported as
  errors = []
  rel = os.path.relpath(path, ROOT)
  for node in ast.walk(tree):
    where = f"{rel}:{getattr(node, 'lineno', 0)}"
    if isinstance(node, ast.Import):
      for alias in node.names:
        full = _full_name(alias.name, user)
        parts = full.split(".")
        _check_chain(parts[0], parts[1:], user, where, errors)
        if alias.asname:
          bound[alias.asname] = full
        else:
          top = alias.name.split(".")[0]
          bound[top] = _full_name(top, user)
    elif isinstance(node, ast.ImportFrom):
      if node.level:
        base = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
        source = f"{base}.{node.module}" if node.module else base
      else:
        source = _full_name(node.module, user)
      parts = source.split(".")
      _check_chain(parts[0], parts[1:], user, where, errors)
      for alias in node.names:
        if alias.name == "*":
          continue
        _check_chain(source, [alias.name], user, where, errors)
        bound[alias.asname or alias.name] = f"{source}.{alias.name}"
  for node in ast.walk(tree):
    where = f"{rel}:{getattr(node, 'lineno', 0)}"
    if isinstance(node, ast.Attribute) and not isinstance(getattr(node, "ctx", None), ast.Del):
      chain = _chain(node)
      if chain and chain[0] in bound:
        parts = bound[chain[0]].split(".")
        # Only the chain's last attribute is new here: shorter chains are nodes of their own.
        _check_chain(".".join(parts + chain[1][:-1]), chain[1][-1:], user, where, errors)
    elif isinstance(node, ast.Call) and len(node.args) >= 2:
      func = _chain(node.func)
      name = node.args[1]
      if (func and func[-1][-1:] in (["setattr"], ["object"]) or func == ("setattr", [])) and (
          isinstance(name, ast.Constant) and isinstance(name.value, str)):
        target = _chain(node.args[0])
        if target and target[0] in bound:
          owner = ".".join(bound[target[0]].split(".") + target[1])
          _check_chain(owner, [name.value], user, where, errors)
  return errors


def test_the_module_index_sees_the_layers():
  for name in ("lakejax.runner", "lakejax.driver", "lakejax._src.slots", "lakejax.study.running",
               "experiments.paper", "tests.test_layers"):
    assert name in MODULES, name
  assert MODULES["lakejax._src"][1] and not MODULES["lakejax.runner"][1]


@pytest.mark.parametrize("user", sorted(MODULES))
def test_no_module_uses_another_modules_private_names(user):
  assert not _private_uses(user, MODULES[user][0])


def test_the_check_finds_each_kind_of_private_use(tmp_path):
  """Each kind of use the check counts, in a scratch module under `experiments/`."""
  cases = {
      "from lakejax.driver import _check_options": "lakejax.driver._check_options",
      "from lakejax import _src": "lakejax._src",
      "import lakejax._src.slots": "lakejax._src",
      "from lakejax import runner\nrunner._train": "lakejax.runner._train",
      "import lakejax\nlakejax.runner._train": "lakejax.runner._train",
      "from lakejax import runner\nsetattr(runner, '_train', None)": "lakejax.runner._train",
      "import lakejax.runner as r\nmonkeypatch.setattr(r, '_train', None)":
          "lakejax.runner._train",
  }
  name = "experiments._scratch_layers"
  for source, owner in cases.items():
    path = tmp_path / "scratch.py"
    path.write_text(source + "\n")
    MODULES[name] = (str(path), False)
    try:
      errors = _private_uses(name, str(path))
    finally:
      del MODULES[name]
    assert any(e.endswith(f"uses {owner}") for e in errors), (source, errors)
  # Inside its package, `lakejax._src` is lakejax's own; object attributes are not modules'.
  path = tmp_path / "inside.py"
  path.write_text("from lakejax._src import slots\nfrom lakejax import layout\n"
                  "layout.RunLayout(1, 1, 1)._asdict()\n")
  MODULES["lakejax._scratch_inside"] = (str(path), False)
  try:
    assert not _private_uses("lakejax._scratch_inside", str(path))
  finally:
    del MODULES["lakejax._scratch_inside"]


def test_run_experiment_takes_the_options_of_run_config():
  params = inspect.signature(driver.run_experiment).parameters
  options = {n: p.default for n, p in params.items() if p.kind is p.KEYWORD_ONLY}
  fields = {f.name: f.default for f in dataclasses.fields(driver.RunConfig)}
  assert list(params)[:4] == ["agent", "env", "keys", "num_episodes"]
  assert fields.pop("num_episodes") is dataclasses.MISSING
  assert options == fields


@pytest.mark.parametrize("options, names", [
    (dict(num_episodes=10, log_every=3), "log_every"),
    (dict(num_episodes=100, log_every=10, chunk_episodes=15), "chunk_episodes"),
    (dict(num_episodes=10, log_every=10, regret="yes"), "regret"),
    (dict(num_episodes=10, log_every=10, resume=True), "checkpoint_path"),
    (dict(num_episodes=10, log_every=10, config={"a": {1, 2}}), "config"),
    (dict(num_episodes=10, log_every=10, devices=[]), "devices"),
    (dict(num_episodes=10, log_every=10, optimal_value=0.5), "regret=True"),
])
def test_run_config_checks_its_options_on_construction(options, names):
  # Before any agent, env or keys exist: the options are checked where they are held.
  with pytest.raises(ValueError, match=names):
    driver.RunConfig(**options)


def test_run_config_is_frozen_and_lays_out_the_run():
  options = driver.RunConfig(100, log_every=10, chunk_episodes=50, regret=np.bool_(True))
  assert options.regret is True
  assert options.layout == lakejax.make_layout(100, 10) and options.chunk_evals == 50 // 10
  with pytest.raises(dataclasses.FrozenInstanceError):
    options.log_every = 20
