"""The public surface of lakejax.stats: every module's `__all__` re-exported, nothing private."""

import importlib
import pkgutil

from absl.testing import absltest

from lakejax import stats

# Every public module of the package, found (a new module cannot be left out of the check).
MODULES = tuple(sorted(m.name for m in pkgutil.iter_modules(stats.__path__)
                       if not m.name.startswith("_")))


class PublicApiTest(absltest.TestCase):

  def test_package_reexports_every_public_name_and_only_those(self):
    names = set()
    for name in MODULES:
      module = importlib.import_module(f"lakejax.stats.{name}")
      for n in module.__all__:
        self.assertIs(getattr(stats, n), getattr(module, n), n)
        self.assertFalse(n.startswith("_"), n)
      names |= set(module.__all__)
    self.assertEqual(set(stats.__all__), names)
    self.assertEqual(list(stats.__all__), sorted(stats.__all__))

  def test_every_module_lists_its_public_definitions(self):
    # A public function or class defined in a module is in that module's `__all__`.
    for name in MODULES:
      module = importlib.import_module(f"lakejax.stats.{name}")
      own = {n for n, v in vars(module).items() if not n.startswith("_") and callable(v)
             and getattr(v, "__module__", None) == module.__name__}
      self.assertLessEqual(own, set(module.__all__), name)


if __name__ == "__main__":
  absltest.main()
