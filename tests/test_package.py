"""The package surface: every public name resolves, no submodule shadows a function of the same name,
and ``python -m warpwave`` is the command line."""
import subprocess
import sys

import warpwave


def test_every_public_name_resolves():
    for name in warpwave.__all__:
        assert getattr(warpwave, name) is not None, name


def test_remesh_is_the_function_even_after_importing_its_module():
    import warpwave.remesher  # noqa: F401  (importing a submodule sets a package attribute)
    assert callable(warpwave.remesh) and warpwave.remesh.__name__ == "remesh"
    from warpwave import remesh
    assert remesh is warpwave.remesher.remesh


def test_python_dash_m_runs_the_cli():
    out = subprocess.run([sys.executable, "-m", "warpwave", "--help"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0
    for command in ("demo", "retarget", "render"):
        assert command in out.stdout


def test_a_plain_checkout_imports_the_kernels():
    """From a checkout on the path (no install: python -S skips site-packages and the editable
    finder), ``warpwave.kernels`` is the top-level kernels/ folder, as the install's package-dir makes it."""
    from pathlib import Path
    root = Path(warpwave.__file__).resolve().parents[1]
    code = ("import sys; sys.path.insert(0, sys.argv[1]); import importlib.util, warpwave.kernels as k; "
            "print(k.__file__); print(importlib.util.find_spec('warpwave.kernels.lifting').origin)")
    out = subprocess.run([sys.executable, "-S", "-c", code, str(root)], capture_output=True, text=True, timeout=60,
                         cwd=str(root.parent))
    assert out.returncode == 0, out.stderr
    init, lifting = out.stdout.split()
    assert Path(init) == root / "kernels" / "__init__.py" and Path(lifting) == root / "kernels" / "lifting.py"


def test_a_checkout_uses_its_own_kernels():
    """Imported from a checkout (no ``warpwave/kernels`` folder), ``warpwave.kernels`` is that checkout's
    top-level kernels/ folder, even where an editable install of another checkout is on the path."""
    from pathlib import Path

    import warpwave.kernels
    root = Path(warpwave.__file__).resolve().parents[1]
    if (root / "warpwave" / "kernels").is_dir():
        return                                   # an installed wheel: kernels/ is inside the package
    assert Path(warpwave.kernels.__file__).resolve() == root / "kernels" / "__init__.py"
