"""One module per layout: the registry, every list of layouts and choices, and the kernels' warp
view are derived from bake/layouts/<name>.py, and importing a layout does not import warp."""

import pkgutil
import subprocess
import sys

import bake.layouts as layouts_pkg
from bake import layouts


def test_registry_is_every_layout_module():
    modules = {m.name for m in pkgutil.iter_modules(layouts_pkg.__path__) if not m.name.startswith("_")}
    with_layout = {m for m in modules if hasattr(__import__(f"bake.layouts.{m}", fromlist=["x"]), "LAYOUT")}
    assert set(layouts.names()) == with_layout
    assert modules - with_layout == {"disk"}  # the disk layouts' shared integrals and warp helpers


def test_choices_and_kernel_tables_are_derived():
    from bake.ingest import FROM_CHOICES
    from bake.kernels.layouts import FAST, FUNCS
    from bake.writers.envmap import TARGETS

    assert FROM_CHOICES == TARGETS == layouts.forms()
    assert set(FUNCS) == set(layouts.names())
    for name in layouts.names():
        k = layouts.get(name).kernels()
        assert FUNCS[name] == (k.to_dir, k.from_dir, k.density, k.inside)
        assert FAST.get(name, {}) == k.fast
    assert layouts.packings() == layouts.get("cube").packings
    assert set(layouts.face_names()) == {"px", "nx", "py", "ny", "pz", "nz", "front", "back"}


def test_importing_the_layouts_does_not_import_warp():
    code = "import sys; import bake.layouts as L; L.names(); import bake.ingest; print('warp' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
