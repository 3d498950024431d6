"""The default model for a motion that comes without one.

Commands that take a motion file and no ``--model`` (check, corrupt, render, simulate,
refine, the demo) build its body here, so they all agree on one rule: a motion is
never the reference that excuses its own artifacts.
"""

from __future__ import annotations

from dataclasses import replace

from act_phys.asset import SkinnedAsset
from act_phys.motion import Motion
from mjcf.builder import Built, build
from mjcf.options import BuildOptions

__all__ = ["build_for_motion"]


def build_for_motion(
    motion: Motion, asset: SkinnedAsset | None = None, options: BuildOptions | None = None
) -> Built:
    """Build the MuJoCo body ``motion`` is to be scored or used on.

    With a skinned ``asset``, every clip of the asset is a reference motion: joint
    limits are inferred from them, contact bodies found on them, and body pairs that
    touch in them are excluded from collision (the asset's own animation shows those
    contacts are part of the character).

    Without one, ``motion`` is the only motion there is. It still decides which joints
    need slide joints (so the model can represent it) and which bodies carry ground
    contact, but joint limits are left free and no pair is excluded because it touches
    in ``motion``: inferring either from the motion being judged would make it pass
    by construction.
    """
    if asset is not None:
        return build(asset.skeleton, asset, tuple(asset.clips.values()), options)
    opts = replace(options or BuildOptions(), limits="none", exclude_reference_overlaps=False)
    return build(motion.skeleton, None, (motion,), opts)
