"""The same models, scene specs and geometry on every CPU (docs/reproducibility.md).

numpy's transcendental ufuncs and OpenBLAS pick kernels by the CPU's SIMD features, and the kernels round
differently; the builders therefore use ``common.fixedmath``. Three ways to see that they no longer depend on
those kernels, each in fresh processes running tests/geometry_digest.py:

- numpy's CPU-dependent ufuncs moved one ulp (what another kernel does): the same digests;
- numpy's SIMD kernels all off (``NPY_DISABLE_CPU_FEATURES``) and OpenBLAS on its oldest x86-64 kernel
  (``OPENBLAS_CORETYPE=Prescott``): the same digests. On a machine with AVX-512 that is the comparison of
  AVX-512 against the baseline; on one with AVX2, of AVX2 against it;
- the builder modules call none of those functions (an AST scan), so a new call cannot creep back in.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys

import pytest
from cli_runner import ROOT, checkout_env

# three processes build every model and spec (~20 s each), with the generator's spec modules (render extra)
pytestmark = [pytest.mark.slow, pytest.mark.blender]

PROBE = ROOT / "tests" / "geometry_digest.py"

# the modules whose results feed models, scene specs, poses, masks and depth
BUILDERS = [
    *sorted(str(p.relative_to(ROOT)) for p in (ROOT / "models" / "strawberry").glob("*.py")),
    *sorted(str(p.relative_to(ROOT)) for p in (ROOT / "models" / "plant").glob("*.py")),
    "models/deform.py",
    "models/export.py",
    "materials/palette.py",
    "bop/model_info.py",
    "bop/raster.py",
    "bop/annotate.py",
    "generator/blender/visibility.py",
    "generator/blender/scene_build.py",
    "generator/blender/field_build.py",
    "generator/run/extra_outputs.py",
    *sorted(str(p.relative_to(ROOT)) for p in (ROOT / "generator" / "spec").glob("*.py")),
]
# numpy (and math) functions whose bits follow the CPU's SIMD or BLAS kernel
CPU_DEPENDENT_CALLS = {
    *(
        f"np.{n}"
        for n in "exp log tan power arctan2 arctan arcsin arccos expm1 log1p cbrt exp2 log2 log10".split()
    ),
    *(
        f"np.{n}"
        for n in "sinh cosh tanh arcsinh arccosh arctanh float_power angle dot einsum tensordot".split()
    ),
    *(f"np.linalg.{n}" for n in "norm svd inv solve det eig eigh lstsq qr".split()),
    *(f"math.{n}" for n in "exp log pow tan atan atan2 asin acos".split()),
}
EXACT_EXPONENTS = (2, 0.5, -1, 1)  # numpy's fast paths for ``a ** k``: square, sqrt, reciprocal, positive


def cpu_dependent_uses(source: str) -> list[str]:
    """``line: what`` for each call of a CPU-dependent function, each ``@`` and each ``**`` other than the
    exact ones (and integer powers of integer literals) in ``source``."""
    found = []
    for n in ast.walk(ast.parse(source)):
        if isinstance(n, ast.Call) and ast.unparse(n.func) in CPU_DEPENDENT_CALLS:
            found.append(f"{n.lineno}: {ast.unparse(n.func)}")
        elif isinstance(n, ast.BinOp | ast.AugAssign) and isinstance(n.op, ast.MatMult):
            found.append(f"{n.lineno}: @")
        elif isinstance(n, ast.BinOp) and isinstance(n.op, ast.Pow):
            exact = isinstance(n.right, ast.Constant) and n.right.value in EXACT_EXPONENTS
            integers = all(
                isinstance(x, ast.Constant) and isinstance(x.value, int) for x in (n.left, n.right)
            )
            if not (exact or integers):
                found.append(f"{n.lineno}: ** {ast.unparse(n.right)}")
    return found


def _digests(*args: str, env: dict | None = None) -> dict[str, str]:
    r = subprocess.run(
        [sys.executable, str(PROBE), *args],
        capture_output=True,
        text=True,
        env=dict(checkout_env(), **(env or {})),
    )
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout)


def _split(d: dict[str, str]) -> tuple[dict[str, str], dict[str, str]]:
    return {k: v for k, v in d.items() if not k.startswith("control/")}, {
        k: v for k, v in d.items() if k.startswith("control/")
    }


@pytest.fixture(scope="module")
def as_usual() -> dict[str, str]:
    return _digests()


def test_the_probe_covers_models_specs_plants_and_props(as_usual):
    built, control = _split(as_usual)
    for prefix in (
        "models/obj_",
        "models/models_info.json",
        "models_eval/",
        "table_top/",
        "field/",
        "plant/",
    ):
        assert any(k.startswith(prefix) for k in built), prefix
    assert {"flower/0", "distractor/rock", "distractor/sphere", "palette"} <= set(built)
    assert len(control) == 3


def test_builders_ignore_one_ulp_changes_of_the_cpu_dependent_ufuncs(as_usual):
    perturbed = _digests("--perturb")
    built, control = _split(as_usual)
    p_built, p_control = _split(perturbed)
    # the perturbation is real: numpy's own results moved
    assert all(control[k] != p_control[k] for k in control), "the one-ulp perturbation changed nothing"
    assert {k for k in built if built[k] != p_built.get(k)} == set()


def test_builders_give_the_same_bytes_with_other_simd_and_blas_kernels(as_usual):
    features = subprocess.run([sys.executable, str(PROBE), "--features"], capture_output=True, text=True)
    assert features.returncode == 0, features.stderr
    other = _digests(
        env={"NPY_DISABLE_CPU_FEATURES": features.stdout.strip(), "OPENBLAS_CORETYPE": "Prescott"}
    )
    built, control = _split(as_usual)
    o_built, o_control = _split(other)
    assert {k for k in built if built[k] != o_built.get(k)} == set()
    # on a machine with AVX2 or AVX-512, numpy's own float32 exp has another kernel there: the switch was real
    from numpy.core import _multiarray_umath as umath

    if umath.__cpu_features__.get("AVX2") or umath.__cpu_features__.get("AVX512F"):
        assert control["control/exp32"] != o_control["control/exp32"]


def test_builder_modules_call_no_cpu_dependent_function():
    found = {m: cpu_dependent_uses((ROOT / m).read_text()) for m in BUILDERS}
    assert {m: f for m, f in found.items() if f} == {}


def test_the_scan_finds_each_kind_of_cpu_dependent_call():
    """Negative control: the scan is not blind."""
    src = "\n".join(
        [
            "a = np.exp(x)",
            "b = x ** 0.8",
            "c = R @ v",
            "d = np.linalg.norm(v)",
            "e = np.einsum('ij,ij->i', a, b)",
            "f = np.linalg.svd(R)",
            "g = math.atan2(y, x)",
            "h = x ** 2 + 2 ** 31 + np.sqrt(x) + fm.exp(x)",  # exact or fixed: not reported
        ]
    )
    assert [f.split(": ", 1)[1] for f in cpu_dependent_uses(src)] == [
        "np.exp",
        "** 0.8",
        "@",
        "np.linalg.norm",
        "np.einsum",
        "np.linalg.svd",
        "math.atan2",
    ]
