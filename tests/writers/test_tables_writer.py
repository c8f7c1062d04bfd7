"""bake.writers.tables: JSON round trip, C header that compiles and holds the exact float32 values."""

import json
import shutil
import subprocess

import numpy as np
import pytest

from bake.errors import FormatError
from bake.writers.tables import write_c_header, write_json


def test_json_round_trip_is_exact_for_float32(tmp_path):
    rng = np.random.default_rng(7)
    arr = rng.standard_normal((3, 4, 2)).astype(np.float32)
    write_json(tmp_path / "t.json", {"name": "x", "n": np.int64(3), "table": arr, "nested": {"c": arr[0]}})
    data = json.loads((tmp_path / "t.json").read_text())
    assert data["table_shape"] == [3, 4, 2] and data["n"] == 3
    back = np.array(data["table"], np.float32).reshape(data["table_shape"])
    np.testing.assert_array_equal(back, arr)  # 9 significant digits round-trip float32 exactly
    assert data["nested"]["c_shape"] == [4, 2]


def test_non_finite_refused_and_nothing_written(tmp_path):
    arr = np.array([1.0, np.nan], np.float32)
    with pytest.raises(FormatError, match="non-finite"):
        write_json(tmp_path / "t.json", {"a": arr})
    with pytest.raises(FormatError, match="non-finite"):
        write_c_header(tmp_path / "t.h", "t", {"a": arr}, "conv")
    assert list(tmp_path.iterdir()) == []


def test_c_header_compiles_and_values_match(tmp_path):
    cc = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if cc is None:
        pytest.skip("no C compiler")
    arr = np.array([[0.1, -2.5e-7, 3.0], [1e20, 0.0, 1.0 / 3.0]], np.float32)
    write_c_header(tmp_path / "lut.h", "my lut", {"table": arr}, "axis u: n.v\nrow v: roughness")
    text = (tmp_path / "lut.h").read_text()
    assert "axis u: n.v" in text and "#define MY_LUT_TABLE_DIM1 3" in text
    (tmp_path / "m.c").write_text(
        '#include <stdio.h>\n#include "lut.h"\nint main(void){for(int i=0;i<6;i++)printf("%.9g\\n",MY_LUT_TABLE[i]);return 0;}\n'
    )
    subprocess.run([cc, "-Wall", "-Werror", "-o", str(tmp_path / "m"), str(tmp_path / "m.c")], check=True, cwd=tmp_path)
    out = subprocess.run([str(tmp_path / "m")], check=True, capture_output=True, text=True).stdout.split()
    np.testing.assert_array_equal(np.array(out, np.float32), arr.ravel())


def test_bad_identifier(tmp_path):
    with pytest.raises(FormatError, match="C identifier"):
        write_c_header(tmp_path / "t.h", "9lives", {"a": np.zeros(1)}, "")
