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


def test_convert_default_size_keeps_the_texel_count_and_the_size_rule():
    """bake convert without --size: the destination has about the source's texel count (its texel
    solid angle), derived from each layout's module, and a size its layout accepts (even lat-long
    and octahedral widths: an odd lat-long width would write a file that is not 2:1)."""
    import numpy as np

    from bake.cli.commands.convert import default_size
    from bake.envmap import EnvMap
    from bake.gates import budget

    for w in (64, 90, 1000):
        env = EnvMap("latlong", np.zeros((1, w // 2, w, 3), np.float32))
        n_src = w * (w // 2)
        for to in layouts.forms():
            size = default_size(env, to)
            name = "cube" if to in (*layouts.packings(), "faces") else to
            lay = layouts.get(name)
            h, wd = lay.face_shape(size)
            lay.check_size(h, wd)
            covered = budget.texels(name, size) * (np.pi / 4 if lay.disk else 1.0)
            assert abs(covered / n_src - 1.0) < 0.1, (w, to, size, covered, n_src)
