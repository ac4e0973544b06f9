"""Write the seed corpora (``corpus/<target>/``): small valid inputs of each kind, and a few hostile ones.

Run once when a target is added (``python fuzz/make_seeds.py``); the files are committed. Seeds from
example-robot-data's URDFs are kept small: the visual, collision and inertial elements are dropped.
"""

from __future__ import annotations

import io
import math
import re
import struct
import sys
from pathlib import Path

import numpy as np

from common import CORPUS

URDF_ARM = """<robot name="arm">
  <link name="base"/><link name="l1"/><link name="l2"/><link name="l3"/><link name="tool"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.3" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.9" upper="2.9" velocity="2.0" effort="10"/></joint>
  <joint name="j2" type="continuous"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.1 0 0.2" rpy="1.5708 0 0"/><axis xyz="0 1 0"/></joint>
  <joint name="j3" type="prismatic"><parent link="l2"/><child link="l3"/>
    <origin xyz="0 0.4 0" rpy="0 0.3 0"/><axis xyz="0.6 0 0.8"/>
    <limit lower="-0.1" upper="0.2" velocity="0.5" effort="10"/></joint>
  <joint name="fixed" type="fixed"><parent link="l3"/><child link="tool"/><origin xyz="0 0 0.1"/></joint>
</robot>
"""

URDF_MIMIC = """<robot name="gripper">
  <link name="a"/><link name="b"/><link name="c"/><link name="d"/>
  <joint name="lift" type="revolute"><parent link="a"/><child link="b"/><axis xyz="1 0 0"/>
    <limit lower="-1" upper="1" velocity="1" effort="1"/></joint>
  <joint name="follow" type="revolute"><parent link="b"/><child link="c"/><origin xyz="0 0 0.2"/>
    <axis xyz="1 0 0"/><limit lower="-2" upper="2" velocity="1" effort="1"/>
    <mimic joint="lift" multiplier="-0.5" offset="0.1"/></joint>
  <joint name="tip" type="revolute"><parent link="c"/><child link="d"/><origin xyz="0 0.1 0.2"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" velocity="3" effort="1"/></joint>
</robot>
"""

MJCF_ARM = """<mujoco model="arm">
  <compiler angle="degree"/>
  <default><joint axis="0 1 0" range="-120 120"/><geom size="0.02" mass="0.3"/></default>
  <worldbody>
    <body name="upper" pos="0 0 0.4" euler="10 0 0">
      <joint name="shoulder" axis="0 0 1" range="-170 170" ref="20"/><geom/>
      <body name="fore" pos="0.35 0 0">
        <joint name="slide" type="slide" axis="1 0 0" range="-0.1 0.2"/>
        <joint name="elbow"/><geom/>
        <body name="hand" pos="0.2 0 0"><joint name="roll" axis="1 0 0" limited="false"/><geom/>
          <site name="tcp" pos="0 0 0.1"/></body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""

HOSTILE_XML = {
    "entity": '<!DOCTYPE r [<!ENTITY a "aaaaaaaaaa">]><robot name="r"><link name="&a;"/></robot>',
    "xinclude": (
        '<robot name="r" xmlns:xi="http://www.w3.org/2001/XInclude"><link name="a"/>'
        '<xi:include href="/etc/hostname" parse="text"/></robot>'
    ),
    "cycle": (
        '<robot name="r"><link name="a"/><link name="b"/>'
        '<joint name="x" type="revolute"><parent link="a"/><child link="b"/><limit lower="0" upper="1" '
        'velocity="1" effort="1"/></joint><joint name="y" type="revolute"><parent link="b"/><child link="a"/>'
        '<limit lower="0" upper="1" velocity="1" effort="1"/></joint></robot>'
    ),
}


def _stripped(path: str) -> bytes:
    """An example-robot-data URDF without its visual, collision, inertial and gazebo elements."""
    import importlib.metadata

    dist = importlib.metadata.distribution("example-robot-data")
    match = [f for f in dist.files or () if f.as_posix().endswith(path)]
    xml = Path(str(match[0].locate())).read_text()
    for tag in ("visual", "collision", "inertial", "gazebo", "transmission"):
        xml = re.sub(rf"<{tag}\b.*?</{tag}>", "", xml, flags=re.S)
    xml = re.sub(r"<!--.*?-->", "", xml, flags=re.S)
    return re.sub(r"\n\s*\n+", "\n", xml).encode()


def _frame(sender: int, payload: bytes) -> bytes:
    """One datagram of the server target's input."""
    return bytes([sender]) + struct.pack("<H", len(payload)) + payload


def _packets() -> tuple[dict[str, bytes], dict[str, bytes]]:
    """Seeds of the packet and the server targets."""
    from robustik import protocol as p
    from robustik import robots
    from robustik.commands.serve import default_q0

    robot = robots.puma560()
    q0 = default_q0(robot)

    def pose(step: float) -> tuple[float, ...]:
        return p.matrix_to_pose(robot.fk(q0 + step))

    t = 10**12
    hello = p.Hello(7, t).encode()
    cmds = [p.Command(7, i, t + i * 10**6, pose(0.001 * i)).encode() for i in range(1, 6)]  # type: ignore[arg-type]
    nan_pose = (math.nan, *pose(0.0)[1:])
    packet = {
        "hello": hello,
        "bye": p.Bye(7, t).encode(),
        "command": cmds[0],
        "command-nan": p.Command(7, 2, t, nan_pose).encode(),  # type: ignore[arg-type]
        "command-quaternion": p.Command(7, 3, t, (*pose(0.0)[:3], 0.5, 0.5, 0.5, 0.6)).encode(),  # type: ignore[arg-type]
        "command-far": p.Command(7, 4, t, (1e6, *pose(0.0)[1:])).encode(),  # type: ignore[arg-type]
        "refused": p.Refused(7, 3, p.Reason.BUSY).encode(),
        "welcome": p.Welcome(7, 1000.0, 0.02, 1.0, 0.05, 3, pose(0.0), q0).encode(),  # type: ignore[arg-type]
        "reply": p.Reply(7, 1, t, p.Status.SINGULAR, p.Reason.OK, 40_000, 1, 0.01, 0.8, q0).encode(),
        "prefix": p.PREFIX.pack(p.MAGIC, p.VERSION, 1, 0),
        "empty": b"",
        # Version 2: each new kind, valid and hostile.
        "v2-hello": p.Hello(7, t, 2).encode(),
        "v2-command": p.Command(7, 1, t, pose(0.0), 2).encode(),  # type: ignore[arg-type]
        "v2-masked": p.MaskedCommand(7, 2, t, pose(0.0), (1.0, 1.0, 1.0, 0.0, 0.0, 1.0)).encode(),  # type: ignore[arg-type]
        "v2-masked-zero": p.MaskedCommand(7, 2, t, pose(0.0), (0.0,) * 6).encode(),  # type: ignore[arg-type]
        "v2-twist": p.Twist(7, 3, t, (0.01, 0.0, 0.0, 0.0, 0.0, 0.1), 0).encode(),
        "v2-twist-frame": p.Twist(7, 3, t, (0.01, 0.0, 0.0, 0.0, 0.0, 0.1), 7).encode(),
        "v2-sync": p.Sync(7, 4, t, q0).encode(),
        "v2-sync-nan": p.Sync(7, 4, t, np.full(robot.n, math.nan)).encode(),
        "v2-hold": p.Hold(7, 5, t).encode(),
        "v2-reply": p.Reply(7, 1, t, p.Status.HELD, p.Reason.OK, 40_000, 1, 0.01, 0.8, q0, 2, q0).encode(),
    }
    intruder = p.Command(9, 1, t, pose(0.0)).encode()  # type: ignore[arg-type]
    server = {
        "session": _frame(0, hello) + b"".join(_frame(0, c) for c in cmds) + _frame(0, p.Bye(7, t).encode()),
        "intruder": (
            _frame(0, hello)
            + _frame(1, p.Hello(9, t).encode())
            + _frame(0, cmds[0])
            + _frame(1, intruder)
            + _frame(0, cmds[1])
        ),
        "bad-poses": b"".join(
            _frame(0, d) for d in (hello, packet["command-nan"], packet["command-quaternion"], cmds[2])
        ),
        "replay": _frame(0, hello)
        + _frame(0, cmds[1])
        + _frame(0, cmds[0])
        + _frame(0, cmds[1])
        + _frame(0, p.Command(7, 9, 1, pose(0.0)).encode()),  # type: ignore[arg-type]
        "junk": _frame(0, b"RKTP\x01\x02\x00\x00")
        + _frame(1, bytes(88))
        + _frame(0, hello)
        + _frame(0, b"\xff" * 300),
        "no-session": _frame(0, cmds[0]) + _frame(1, p.Bye(7, t).encode()),
        "v2-kinds": _frame(0, p.Hello(7, t, 2).encode())
        + b"".join(
            _frame(0, d)
            for d in (
                p.MaskedCommand(7, 1, t, pose(0.01), (1.0, 1.0, 1.0, 0.0, 0.0, 0.0)).encode(),  # type: ignore[arg-type]
                p.Twist(7, 2, t + 10**6, (0.05, 0.0, 0.0, 0.0, 0.0, 0.2), 1).encode(),
                p.Twist(7, 3, t + 2 * 10**6, (0.0, 0.05, 0.0, 0.1, 0.0, 0.0), 2).encode(),
                p.Sync(7, 4, t + 3 * 10**6, q0 + 0.01).encode(),
                p.Hold(7, 5, t + 4 * 10**6).encode(),
                packet["v2-masked-zero"][:16]
                + struct.pack("<QQ", 6, t + 5 * 10**6)
                + packet["v2-masked-zero"][32:],
                p.Sync(7, 7, t + 6 * 10**6, q0 + 1.0).encode(),
                packet["v2-twist-frame"][:16]
                + struct.pack("<QQ", 8, t + 7 * 10**6)
                + packet["v2-twist-frame"][32:],
            )
        ),
    }
    return packet, server


def _npy(array: np.ndarray) -> bytes:
    out = io.BytesIO()
    np.save(out, array)
    return out.getvalue()


def main() -> None:
    """Write every corpus."""
    seeds: dict[str, dict[str, bytes]] = {
        "urdf": {
            "arm": URDF_ARM.encode(),
            "mimic": URDF_MIMIC.encode(),
            **{k: v.encode() for k, v in HOSTILE_XML.items()},
        },
        # Chains (fuzz_chain.py): joint count, then per joint a type byte and numbers (bytes < 128
        # pick a special value), and a mimic byte from the second joint on.
        "chain": {
            "three": bytes(
                [2, 0, 1, 1, 14, 0, 0, 0, 0, 0, 2, 3, 8, 2, 1, 1, 5, 6, 0, 0, 0, 2, 0, 2, 10, 3, 4]
            ),
            "prismatic-mimic": bytes(
                [1, 2, 6, 7, 0, 0, 0, 0, 2, 0, 0, 3, 2, 4, 1, 0, 0, 0, 0, 0, 0, 2, 0, 0, 3, 2, 0]
            ),
            "raw-doubles": bytes([0, 0])
            + b"".join(bytes([200]) + struct.pack("<d", v) for v in (0.1, -0.2, 1e-3)),
        },
        "mjcf": {"arm": MJCF_ARM.encode(), "entity": b'<!DOCTYPE m [<!ENTITY a "aaaa">]><mujoco/>'},
        "targets": {
            "csv": b"\0x,y,z,qx,qy,qz,qw\n# a comment\n0.4,0.1,0.5,0,0,0,1\n"
            b"0.3,-0.2,0.6,0.7071068,0,0,0.7071068\n",
            "csv-bad": b"\0 0.4, 0.1, nan, 0, 0, 0, 1\n1,2\n",
            "npy-rows": b"\1" + _npy(np.array([[0.4, 0.1, 0.5, 0, 0, 0, 1.0], [0.3, 0, 0.2, 0, 1.0, 0, 0]])),
            "npy-matrices": b"\1" + _npy(np.stack([np.eye(4), np.diag([1.0, -1, -1, 1])])),
        },
    }
    seeds["packet"], seeds["server"] = _packets()
    try:
        seeds["urdf"]["ur5"] = _stripped("ur_description/urdf/ur5_robot.urdf")
        seeds["urdf"]["panda"] = _stripped("panda_description/urdf/panda.urdf")
    except (ImportError, IndexError, OSError) as exc:  # example-robot-data is a test extra
        print(f"example-robot-data seeds skipped: {exc}", file=sys.stderr)
    for target, files in seeds.items():
        folder = CORPUS / target
        folder.mkdir(parents=True, exist_ok=True)
        for name, data in files.items():
            (folder / name).write_bytes(data)


if __name__ == "__main__":
    main()
