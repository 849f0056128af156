"""Collision checks: a compiled (numba) broad phase, then FCL's exact narrow phase on the survivors."""

from simbench.collision.broadphase import candidate_pairs
from simbench.collision.narrowphase import BoxCollider, PolygonCollider, rotations

__all__ = ["BoxCollider", "PolygonCollider", "candidate_pairs", "rotations"]
