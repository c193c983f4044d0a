import struct
import zlib

import numpy as np

from server.robot.kinematics import rest_posture


def demo_body(arm="left", samples=50, **extra):
    start = rest_posture(arm)
    path = np.linspace(start, start + np.array([-0.5, 0.3, 0.2, 0.1, 0.3]) * (1 if arm == "left" else -1), samples)
    return {"arm": arm, "rate_hz": 50, "samples": path.tolist(), **extra}


def prediction_body():
    """The mark of example target p20 (left side of the bench), both arms at rest."""
    return {
        "cx": 0.5,
        "cy": 0.28,
        "head_pitch": 0.137,
        "head_yaw": 0.397,
        "left_joints": rest_posture("left").tolist(),
        "right_joints": rest_posture("right").tolist(),
    }


def png_declaring(width: int, height: int) -> bytes:
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    chunk = b"IHDR" + ihdr
    return b"\x89PNG\r\n\x1a\n" + struct.pack(">I", 13) + chunk + struct.pack(">I", zlib.crc32(chunk)) + b"\0" * 64


def add_model(client, kind="gru", arm="left", **columns) -> int:
    """A model row (its file is never read by the tests that use this)."""
    from storage.models import Model

    with client.app.state.sessions() as session:
        columns = {"artifact": f"train/x/{kind}.pt", **columns}
        model = Model(kind=kind, arm=arm, params={}, sha256="0" * 64, **columns)
        session.add(model)
        session.commit()
        return model.id
