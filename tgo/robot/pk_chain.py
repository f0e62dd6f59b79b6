"""pytorch-kinematics' chain of a URDF, whose frame and joint orders tgo follows.

Example::

    from tgo.robot.builtin import panda_urdf_path
    from tgo.robot.pk_chain import build_chain, chain_frames
    chain = build_chain(panda_urdf_path().read_text())
    names, parents = chain_frames(chain)      # frame names in chain order, each frame's parent (-1: root)
"""

from __future__ import annotations

import pytorch_kinematics as pk
from pytorch_kinematics.urdf_parser_py.xml_reflection import core as _urdf_core

__all__ = ["build_chain", "chain_frames"]

# pytorch-kinematics' URDF parser prints a warning for every tag it does not know.
_urdf_core.on_error = lambda message: None


def build_chain(urdf: str) -> "pk.Chain":
    """pytorch-kinematics' chain of a URDF text (tgo follows its frame and joint orders); a
    ValueError when its parser fails."""
    try:
        return pk.build_chain_from_urdf(urdf)
    except Exception as exc:  # its parser raises many kinds of errors
        raise ValueError(f"could not parse URDF: {exc}") from exc


def chain_frames(chain: "pk.Chain") -> tuple[list[str], list[int]]:
    """The frame names of a chain in its order (``chain.idx_to_frame``) and each frame's parent
    index (-1 for the root), read off its public ``parents_indices`` (root-to-frame paths)."""
    names = [chain.idx_to_frame[i] for i in range(len(chain.idx_to_frame))]
    parents = [int(p[-2]) if len(p) > 1 else -1 for p in chain.parents_indices]
    return names, parents
