"""act-phys: physics-grounded validation, refinement and robot retargeting for
skeleton animation of any topology.

Everything physical happens on a MuJoCo model plus a qpos trajectory; this package
holds the animation-domain data model (:class:`Skeleton`, :class:`Motion`,
:class:`Tracks`, :class:`SkinPrior`), the file formats and the checks.
"""

from act_phys.asset import SkinnedAsset
from act_phys.errors import (
    ActPhysError,
    FormatError,
    InputError,
    MappingError,
    ModelBuildError,
    MotionError,
    SkeletonError,
    SolverError,
)
from act_phys.io import load, load_asset, save
from act_phys.motion import Motion
from act_phys.skeleton import EndSite, Skeleton, SourceInfo
from act_phys.tracks import SkinPrior, Tracks

__version__ = "0.1.0"

__all__ = [
    "ActPhysError",
    "EndSite",
    "FormatError",
    "InputError",
    "MappingError",
    "ModelBuildError",
    "Motion",
    "MotionError",
    "Skeleton",
    "SkeletonError",
    "SkinPrior",
    "SkinnedAsset",
    "SolverError",
    "SourceInfo",
    "Tracks",
    "__version__",
    "check",
    "load",
    "load_asset",
    "save",
]


def check(*args, **kwargs):  # type: ignore[no-untyped-def]
    """Score a motion's physical plausibility: :func:`act_phys.checks.check` (imported
    lazily so that ``import act_phys`` does not load MuJoCo)."""
    from act_phys.checks import check as _check

    return _check(*args, **kwargs)
