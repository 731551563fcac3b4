"""Unity's pre-grasp push in free replays: does it bring our grasps closer to the human's?

thesis-system.md §2.1.8: in the haptic condition the thesis' `HapticHand` pushed the touched object before the
grasp, every frame, along each touching fingertip's local -Y (the palmar side: the way the finger curls) with
20000 x dt x (0.25 - distance) x 0.02, about 100 dt N. Forces added per frame are applied at the next physics step,
so at Unity's 50 Hz step that is about 2 N per touching finger whatever the frame rate. This replays a set free
(CPU MuJoCo, the VE as it is otherwise) with that force on the object at each touching fingertip, along the
direction its distal joint closes, until the grasp, and writes the replay summary beside the push-free one.

    python benchmarks/pregrasp_push.py DATA [DATA ...] [--newtons 0,2] [--out benchmarks/results/pregrasp_push.json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("JAX_PLATFORMS", "cpu")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

import record.replay as replay  # noqa: E402
from mjx_scenes.cpu_sim import CpuSim  # noqa: E402

HINGE = mujoco.mjtJoint.mjJNT_HINGE


def pushing_sim(newtons: float) -> type[CpuSim]:
    """A CpuSim whose touching fingertips push the free object with `newtons` each before the grasp."""

    class PushingSim(CpuSim):
        def __init__(self, scene, pin_until_grasp: bool = False):
            super().__init__(scene, pin_until_grasp)
            m, names = self.model, [j.name for j in scene.hand.joints]
            self._closing: list[tuple[int, float] | None] = []  # per finger: (its distal hinge's dof, closing sign)
            for g in scene.tip_geoms:
                if g < 0:
                    self._closing.append(None)
                    continue
                b = int(m.geom_bodyid[g])
                while not (hinges := [j for j in range(m.njnt) if m.jnt_bodyid[j] == b and m.jnt_type[j] == HINGE]):
                    b = int(m.body_parentid[b])
                j = hinges[-1]
                spec = scene.hand.joints[names.index(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j))]
                self._closing.append((int(m.jnt_dofadr[j]), float(np.sign(spec.closed_deg - spec.open_deg))))
            self._jac = np.zeros((3, m.nv))

        def reset(self, *a, **k) -> None:
            super().reset(*a, **k)
            self.data.qfrc_applied[:] = 0.0
            self._touching = np.zeros(5, dtype=bool)

        def substep(self, command, targets=None):
            s, m, d = self.scene, self.model, self.data
            d.qfrc_applied[:] = 0.0
            if not (bool(self.state.held) or bool(self.state.released)):
                for k in np.flatnonzero(self._touching):
                    if self._closing[k] is None:
                        continue
                    dof, sign = self._closing[k]
                    g = s.tip_geoms[k]
                    p = d.geom_xpos[g]
                    mujoco.mj_jac(m, d, self._jac, None, p, m.geom_bodyid[g])
                    v = sign * self._jac[:, dof]  # where the fingertip goes as its last joint closes
                    if np.linalg.norm(v) > 1e-9:
                        f = newtons * v / np.linalg.norm(v)
                        mujoco.mj_applyFT(m, d, f, np.zeros(3), p, s.object_body, d.qfrc_applied)
            ev = super().substep(command, targets)
            self._touching = np.asarray(ev.touch, dtype=bool)
            return ev

    return PushingSim


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("data", nargs="+")
    ap.add_argument("--newtons", default="0,2", help="push per touching fingertip, comma-separated (0: the VE)")
    ap.add_argument("--out", default="benchmarks/results/pregrasp_push.json")
    args = ap.parse_args()
    try:
        forces = [float(v) for v in args.newtons.split(",")]
    except ValueError:
        print(f"error: --newtons {args.newtons!r}: comma-separated numbers", file=sys.stderr)
        return 2
    out = Path(args.out)
    table = json.loads(out.read_text()) if out.exists() else {}
    keys = ("task", "demos", "success", "success_without_grasp", "grasp_agreement", "grasped", "outcomes", "seconds")
    for data in args.data:
        for n in forces:
            replay.CpuSim = pushing_sim(n) if n else CpuSim
            try:
                r = replay.replay_dataset(data, progress=False)
            except replay.DatasetError as e:
                print(f"error: {e}", file=sys.stderr)
                return 1
            row = {k: r[k] for k in keys}
            table.setdefault(r["task"], {})[f"{n:g}N"] = row
            print(
                f"{r['task']:13s} push {n:g} N: success {r['success']:.1%}, grasp ±2 {r['grasp_agreement']:.1%}, "
                f"{r['outcomes']} ({r['seconds']:.0f} s)",
                flush=True,
            )
    table["command"] = " ".join(["python", "benchmarks/pregrasp_push.py"] + sys.argv[1:])
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(table, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
