"""warpwave: facial motion retargeting with subdivision wavelets (Min & Jung), with Warp kernels.

Public names are imported lazily so that ``import warpwave`` stays light (Warp and SciPy load only
when a name that needs them is used).
"""
from importlib import import_module

__version__ = "0.1.0"


def _kernels_from_checkout() -> None:
    """Make ``warpwave.kernels`` the top-level ``kernels/`` folder when warpwave is imported from a
    checkout (on ``PYTHONPATH``, or an editable install of it). A wheel ships that folder as
    ``warpwave/kernels`` (``package-dir`` in pyproject.toml) and needs nothing here; a checkout has no
    ``warpwave/kernels``, so without this the Warp bridge could not import its kernels. The checkout's
    own folder wins over whatever an installed finder would give: with another checkout installed in
    editable mode, that finder maps ``warpwave.kernels`` to the other checkout's kernels, which would
    not match this checkout's bridge. Only the package is registered here; its modules (which import
    Warp) still load on first use."""
    import importlib.util
    import sys
    from pathlib import Path

    name = __name__ + ".kernels"
    here = Path(__file__).resolve().parent
    folder = here.parent / "kernels"
    if name in sys.modules or (here / "kernels").is_dir() or not (folder / "__init__.py").is_file():
        return
    spec = importlib.util.spec_from_file_location(name, folder / "__init__.py",
                                                  submodule_search_locations=[str(folder)])
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    globals()["kernels"] = module           # as the import system binds a subpackage it loads


_kernels_from_checkout()

# public name -> submodule that defines it
_EXPORTS = {
    "MeshTopology": "mesh",
    "Hierarchy": "hierarchy",
    "butterfly_matrix": "butterfly",
    "prediction_matrix": "butterfly",
    "butterfly_stencils": "butterfly",
    "subdivide": "butterfly",
    "WaveletTransform": "wavelets",
    "vertex_normals": "frames",
    "principal_frames": "frames",
    "consistent_frames": "frames",
    "paired_frames": "frames",
    "PrincipalFrames": "frames",
    "LocalFrames": "frames",
    "Retargeter": "retarget",
    "RetargetPlan": "retarget",
    "build_plan": "retarget",
    "remesh": "remesher",
    "read_mesh": "io",
    "write_mesh": "io",
    "read_animation": "io",
    "write_animation": "io",
    "open_animation": "io",
    "AnimationWriter": "io",
    "AnimationFileError": "io",
    "Remesh": "remesher",
    "RemeshQualityWarning": "remesher",
    "FaceRetargeter": "pipeline",
    "view": "viewer",
}
_SUBMODULES = {"baselines", "io", "data", "mesh", "hierarchy", "butterfly", "wavelets", "frames",
               "retarget", "remesher", "remeshing", "warp_backend", "pipeline", "correspondence",
               "contacts", "rig", "checks", "batch", "viewer"}

__all__ = sorted(_EXPORTS) + ["baselines", "io", "data"]


def __getattr__(name):
    if name in _EXPORTS:
        value = getattr(import_module(f".{_EXPORTS[name]}", __name__), name)
        globals()[name] = value
        return value
    if name in _SUBMODULES:
        return import_module(f".{name}", __name__)
    raise AttributeError(f"module 'warpwave' has no attribute {name!r}")


def __dir__():
    return __all__
