"""The co-visibility graph of a rig: which cameras see the board in the same frames.

Cameras are the vertices; two cameras are joined by an edge weighted by the number of frames
in which both have their own board pose (enough dots for PnP). The rig can be calibrated only
when this graph is connected: a camera is then tied to the reference through a chain of
cameras that share frames, even when it never shares one with the reference itself. The
initial transforms follow a maximum-weight spanning tree (the chain of edges with the most
shared frames), the joint solve then uses every frame.

Symbols: ``C`` cameras, ``F`` frames.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

__all__ = ["shared_frames", "components", "spanning_tree", "describe_components"]


def shared_frames(has_pose: np.ndarray) -> np.ndarray:
    """(C, C) int: frames in which both cameras have a pose (diagonal: each camera's own count).

    Parameters
    ----------
    has_pose : (F, C) bool
    """
    a = np.asarray(has_pose, bool).astype(int)
    if a.ndim != 2:
        raise ValueError(f"has_pose must be (F, C), got shape {a.shape}")
    return a.T @ a


def components(shared: np.ndarray) -> list[list[int]]:
    """Connected components of the graph with an edge where ``shared[a, b] > 0`` (``a != b``).

    Returns
    -------
    list of lists of camera indices, each sorted; the component of camera 0 first, then by
    smallest member.
    """
    S = np.asarray(shared)
    C = S.shape[0]
    seen = np.zeros(C, bool)
    out = []
    for s in range(C):
        if seen[s]:
            continue
        comp, stack = [], [s]
        seen[s] = True
        while stack:
            a = stack.pop()
            comp.append(a)
            for b in range(C):
                if b != a and not seen[b] and S[a, b] > 0:
                    seen[b] = True
                    stack.append(b)
        out.append(sorted(comp))
    return out


def spanning_tree(shared: np.ndarray, root: int) -> list[tuple[int, int]]:
    """Maximum-weight spanning tree grown from ``root`` (Prim's algorithm).

    At each step the edge with the most shared frames between a camera already in the tree
    and one outside is added (ties: the smaller parent, then the smaller child index), so that
    every initial transform comes from as many frames as the graph allows.

    Returns
    -------
    list of (parent, child) camera indices, in the order added (a parent always precedes its
    child). Shorter than ``C - 1`` when the graph is not connected.
    """
    S = np.asarray(shared)
    C = S.shape[0]
    if not 0 <= root < C:
        raise ValueError(f"root {root} out of range for {C} cameras")
    inside = {int(root)}
    edges: list[tuple[int, int]] = []
    while len(inside) < C:
        best = None
        for a in sorted(inside):
            for b in range(C):
                if b in inside or S[a, b] <= 0:
                    continue
                if best is None or S[a, b] > S[best[0], best[1]]:
                    best = (a, b)
        if best is None:
            break
        edges.append(best)
        inside.add(best[1])
    return edges


def describe_components(comps: Sequence[Sequence[int]], names: Sequence[str]) -> str:
    """``"{cam0, cam1} | {cam2}"``: the components by camera name."""
    return " | ".join("{" + ", ".join(str(names[c]) for c in comp) + "}" for comp in comps)
