"""A meshcat ``Animation`` built from whole arrays: one typed-array track per property.

meshcat's own :class:`meshcat.animation.Animation` stores one ``{"time", "value"}`` dict per key
and inserts keys one by one; for a 30 s run at 30 keyframes/s and 27 animated nodes that is 50 000
dicts, 2.5 s of Python and 20 bytes of msgpack keys per value.  :class:`TrackAnimation` lowers to
the same ``set_animation`` command, but each track carries ``times`` and ``values`` as float32
arrays (msgpack ext 0x17, which meshcat's viewer decodes into ``Float32Array``), the form
``THREE.KeyframeTrack.parse`` accepts directly.  The viewer sees the same clips and tracks.
"""

from __future__ import annotations

import numpy as np

__all__ = ["TrackAnimation", "quaternions_xyzw"]


def quaternions_xyzw(R: np.ndarray) -> np.ndarray:
    """Unit quaternions (x, y, z, w) of a stack of rotation matrices, signs kept continuous.

    Parameters
    ----------
    R : ndarray (F, 3, 3)

    Returns
    -------
    ndarray (F, 4)
        three.js order (x, y, z, w); consecutive quaternions have a non-negative dot product.
    """
    R = np.asarray(R, dtype=float)
    m00, m11, m22 = R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]
    tr = m00 + m11 + m22
    cand = np.stack([tr, m00, m11, m22], axis=1)
    k = np.argmax(cand, axis=1)
    q = np.empty((len(R), 4))
    # w largest
    s = np.sqrt(np.maximum(1.0 + tr, 1e-300)) * 2.0
    q0 = np.stack(
        [(R[:, 2, 1] - R[:, 1, 2]) / s, (R[:, 0, 2] - R[:, 2, 0]) / s, (R[:, 1, 0] - R[:, 0, 1]) / s, 0.25 * s], axis=1
    )
    s = np.sqrt(np.maximum(1.0 + m00 - m11 - m22, 1e-300)) * 2.0
    q1 = np.stack(
        [0.25 * s, (R[:, 0, 1] + R[:, 1, 0]) / s, (R[:, 0, 2] + R[:, 2, 0]) / s, (R[:, 2, 1] - R[:, 1, 2]) / s], axis=1
    )
    s = np.sqrt(np.maximum(1.0 + m11 - m00 - m22, 1e-300)) * 2.0
    q2 = np.stack(
        [(R[:, 0, 1] + R[:, 1, 0]) / s, 0.25 * s, (R[:, 1, 2] + R[:, 2, 1]) / s, (R[:, 0, 2] - R[:, 2, 0]) / s], axis=1
    )
    s = np.sqrt(np.maximum(1.0 + m22 - m00 - m11, 1e-300)) * 2.0
    q3 = np.stack(
        [(R[:, 0, 2] + R[:, 2, 0]) / s, (R[:, 1, 2] + R[:, 2, 1]) / s, 0.25 * s, (R[:, 1, 0] - R[:, 0, 1]) / s], axis=1
    )
    for i, qi in enumerate((q0, q1, q2, q3)):
        q[k == i] = qi[k == i]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    if len(q) > 1:  # continuous signs: flip where the dot product with the previous one is < 0
        flips = np.cumsum(np.concatenate([[0], (np.sum(q[1:] * q[:-1], axis=1) < 0).astype(int)])) % 2
        q[flips == 1] *= -1.0
    return q


def _f32(x) -> object:
    import umsgpack

    return umsgpack.Ext(0x17, np.ascontiguousarray(x, dtype=np.float32).tobytes())


class TrackAnimation:
    """Clips of whole-array tracks, lowered like :class:`meshcat.animation.Animation`.

    Parameters
    ----------
    default_framerate : float
        Clip ``fps``: key times are in "frames" and play at this many per second.
    """

    def __init__(self, default_framerate: float = 30.0):
        self.default_framerate = float(default_framerate)
        self.clips: dict[str, list[dict]] = {}

    @property
    def n_tracks(self) -> int:
        """Tracks in all clips."""
        return sum(len(v) for v in self.clips.values())

    def add_track(self, path: str, prop: str, jstype: str, times, values) -> None:
        """One track of one node.

        Parameters
        ----------
        path : str
            Full meshcat path (``/meshcat/...``).
        prop : str
            three.js property (``position``, ``quaternion``, ``visible``, ``material.color`` …).
        jstype : str
            three.js track type (``vector3``, ``quaternion``, ``boolean``, ``color``, ``number``).
        times : array_like (K,)
            Key times (frames), increasing.
        values : array_like (K, d) or (K,)
            Numbers (float32 arrays) or, for ``boolean``, a list of bools.
        """
        times = np.asarray(times, dtype=float)
        if jstype == "boolean":
            track = {
                "name": "." + prop,
                "type": jstype,
                "keys": [{"time": float(t), "value": bool(v)} for t, v in zip(times, values)],
            }
        else:
            track = {"name": "." + prop, "type": jstype, "times": _f32(times), "values": _f32(np.ravel(values))}
        self.clips.setdefault(path, []).append(track)

    def add_poses(self, path: str, times, T) -> None:
        """Position and quaternion tracks of one node from its 4×4 poses.

        Parameters
        ----------
        path : str
            Full meshcat path.
        times : array_like (K,)
        T : ndarray (K, 4, 4)
        """
        T = np.asarray(T, dtype=float)
        self.add_track(path, "position", "vector3", times, T[:, :3, 3])
        self.add_track(path, "quaternion", "quaternion", times, quaternions_xyzw(T[:, :3, :3]))

    def lower(self) -> list[dict]:
        """The ``animations`` field of meshcat's ``set_animation`` command."""
        return [
            {"path": path, "clip": {"fps": self.default_framerate, "name": "default", "tracks": tracks}}
            for path, tracks in self.clips.items()
        ]
