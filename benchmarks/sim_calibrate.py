"""Calibrate the physics judge's scene from CLANT's recorded trajectories; write calibration.json.

    python benchmarks/sim_calibrate.py [--clant /work/shared/CLANT] [--out crossllm/sim/calibration.json]

CLANT holds one recorded joint trajectory per action code (every sample of an action repeats
it). The scene's unknowns - cube edge, table height, the three cube centres - are chosen so that
these 12 recorded trajectories do what their codes say in the simulator of crossllm/sim, and the
judge's threshold and per-action references are then read from the same replays:

``table_height``  The lowest point any robot primitive reaches in any recorded frame (MuJoCo
                  forward kinematics of the scene's geoms), less ``TABLE_CLEARANCE`` (5 mm): no
                  recorded motion touches the table, and the pushes and pulls, which lower the
                  hand furthest, sweep just above it.
``cube_size``     Searched over ``--sizes`` (edge, metres; default ``CUBE_SIZES``): the size whose
                  best placement (below) has the most of the 12 actions move their cube at least
                  ``MOVE_OK``, then the largest smallest move. It sets the
                  cube's top and so which hand passes count as touching it: the pulls lift the
                  hand over their cube, the slides and pushes sweep into it at their height.
``cube_xy``       Per position (L, M, R), searched on a ``GRID_STEP`` (1 cm) grid: x from 5 cm
                  in front of the resting palm to the furthest palm point of any recorded frame,
                  y within ``Y_SPAN`` of the palm's y at the end of that position's recorded PUSH
                  (``kinematics.py``: +0.20, +0.02, -0.17 m). A candidate must (a) keep at least
                  ``CLEARANCE`` (4 mm) from every robot primitive in every frame (and every
                  midpoint between frames) of the 8 recorded actions of the other positions and
                  in the rest pose (static collision check), and (b) it maximises how many of the position's own 4 recorded
                  actions move the cube at least ``MOVE_OK`` along their direction in a physics
                  replay, then the smallest such move (other cubes parked out of reach; a displacement further than
                  ``MAX_ANGLE_DEG`` from the commanded direction counts as a negative move).
``reference_move``  Each action's move along its direction when its recorded trajectory is
                  replayed in the final scene with all three cubes (``perfect`` needs at least that).
``min_move``      ``MOVE_OK`` = 1 cm, a fifth of the cube's edge: the paper's "moved beyond a
                  minimal threshold" gives no figure; a hand that merely grazes its cube moves it
                  a few mm, a stroke that does the action moves it several cm (the recorded
                  replays: see ``reference_move``). The same bar ranks placements above.

The script prints what it tried and refuses to write a scene in which a recorded trajectory is
not successful (pass ``--force`` to write it anyway, e.g. to inspect it).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

TABLE_CLEARANCE = 0.005
CUBE_SIZES = (0.05, 0.055, 0.06, 0.065)
Y_SPAN = 0.06
GRID_STEP = 0.01
CLEARANCE = 0.004
MOVE_OK = 0.01  # the judge's min_move: a cube moved 1 cm (a fifth of its edge) has been moved
FAR = {"L": (0.65, 0.3), "M": (0.65, 0.0), "R": (0.65, -0.3)}  # parked beyond any reach


def _default_clant() -> str:
    env = os.environ.get("CROSSLLM_DATA")
    return env or str(ROOT.parent / "shared" / "CLANT")


def lowest_robot_point(model, refs) -> float:
    """Lowest z of any robot geom (capsule: both ends less radius; box: its 8 corners)."""
    import mujoco

    from crossllm.sim.scene import SceneIndex

    d = mujoco.MjData(model)
    ix = SceneIndex.of(model)
    robot = [g for g in range(model.ngeom) if model.geom_contype[g] == 4]
    low = np.inf
    for traj in refs.values():
        for q in np.deg2rad(traj):
            d.qpos[ix.arm_qpos] = q
            mujoco.mj_kinematics(model, d)
            for g in robot:
                R = d.geom_xmat[g].reshape(3, 3)
                size = model.geom_size[g]
                if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE:
                    ends = d.geom_xpos[g] + np.outer([-size[1], size[1]], R[:, 2])
                    low = min(low, float(ends[:, 2].min() - size[0]))
                else:
                    corners = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
                    low = min(low, float((d.geom_xpos[g] + (corners * size[:3]) @ R.T)[:, 2].min()))
    return low


def clear_of(sim, position: str, xy, foreign: list[np.ndarray]) -> bool:
    """The cube at ``xy`` stays CLEARANCE away from the robot in every frame of ``foreign``."""
    import mujoco

    m, d, ix = sim.model, sim.data, sim.index
    cube_geom = m.geom(f"cube_{position}").id
    saved = m.geom_margin[cube_geom]
    m.geom_margin[cube_geom] = CLEARANCE
    try:
        mujoco.mj_resetData(m, d)
        for k, p in enumerate("LMR"):
            a = ix.cube_qpos[k]
            centre = sim.constants.cube_centre(p)
            centre[:2] = xy if p == position else FAR[p]
            d.qpos[a:a + 3] = centre
            d.qpos[a + 3:a + 7] = (1, 0, 0, 0)
        for traj in foreign:
            # the frames and the midpoints between them: the servos follow the straight line
            # between frames in joint space (crossllm/sim/judge.py: setpoints)
            traj = np.deg2rad(traj)
            path = np.concatenate([traj, (traj[1:] + traj[:-1]) / 2]) if len(traj) > 1 else traj
            for q in path:
                d.qpos[ix.arm_qpos] = q
                mujoco.mj_fwdPosition(m, d)
                for c in d.contact[:d.ncon]:
                    pair = {c.geom1, c.geom2}
                    if cube_geom in pair and any(m.geom_contype[g] == 4 for g in pair):
                        return False
        return True
    finally:
        m.geom_margin[cube_geom] = saved


def own_score(sim, position, xy, own: dict[str, np.ndarray], floor: tuple) -> tuple[tuple, dict]:
    """(number of the position's own actions moving the cube at least MOVE_OK along their
    direction, smallest move) with the other cubes parked out of reach; stops early once the
    count can no longer reach ``floor``'s."""
    from crossllm.sim.judge import MAX_ANGLE_DEG, action_direction, action_position

    moves: dict[str, float] = {}
    cube_xy = {p: FAR[p] for p in "LMR"}
    cube_xy[position] = tuple(xy)
    for j, (code, traj) in enumerate(own.items()):
        disp = sim.replay(traj, cube_xy=cube_xy).displacement[action_position(code), :2]
        move = float(disp @ action_direction(code))
        if move < np.cos(np.radians(MAX_ANGLE_DEG)) * np.linalg.norm(disp):
            move = -abs(move) - 1e-6
        moves[code] = move
        ok = sum(v >= MOVE_OK for v in moves.values())
        if ok + len(own) - j - 1 < floor[0]:
            break
    return (sum(v >= MOVE_OK for v in moves.values()), min(moves.values())), moves


def place(sim, position, own, foreign, x_range, y_centre, log) -> tuple[tuple, tuple, dict]:
    """Best cube centre for ``position`` on the GRID_STEP grid (see the module docstring)."""
    xs = np.arange(x_range[0], x_range[1] + 1e-9, GRID_STEP)
    ys = y_centre + np.arange(-Y_SPAN, Y_SPAN + 1e-9, GRID_STEP)
    best: tuple[tuple, tuple, dict] = ((-1, -np.inf), (np.nan, np.nan), {})
    clear_cells = 0
    for x in xs:
        for y in ys:
            xy = (round(float(x), 4), round(float(y), 4))
            if not clear_of(sim, position, xy, foreign):
                continue
            clear_cells += 1
            score, moves = own_score(sim, position, xy, own, floor=best[0])
            if score > best[0]:
                best = (score, xy, moves)
    score, xy, moves = best
    log(f"    {position}: best {xy}: {score[0]} of {len(own)} move it >= {100 * MOVE_OK:.0f} cm "
        f"({', '.join(f'{c} {100 * v:.1f}' for c, v in moves.items())}); "
        f"{clear_cells} of {len(xs) * len(ys)} cells clear")
    return best


def calibrate(clant: str, sizes=CUBE_SIZES, log=print) -> dict:
    import mujoco

    from crossllm.evaluation.judge import references_from_clant
    from crossllm.evaluation.kinematics import palm_positions
    from crossllm.sim.judge import JudgeConstants, PhysicsSim, verdict_of
    from crossllm.sim.scene import POSITIONS, SceneConstants, build_model

    refs = references_from_clant(clant)
    probe = build_model(SceneConstants(0.05, 0.4, dict(FAR)))  # cubes irrelevant here
    # rounded before use: the file's value must be the one the references were measured with
    # (contact outcomes shift by mm under a 1e-5 m change of the table)
    table = round(lowest_robot_point(probe, refs) - TABLE_CLEARANCE, 4)
    palms = {c: palm_positions(t) for c, t in refs.items()}
    rest_x = float(palms["PUSH-L"][0, :, 0].max())
    max_x = max(float(p[..., 0].max()) for p in palms.values())
    x_range = (round(rest_x + 0.05, 2), round(max_x, 2))
    push_y = {p: float(palms[f"PUSH-{p}"][-1, int(np.argmax(np.ptp(palms[f'PUSH-{p}'][..., 0], 0))),
                                         1]) for p in POSITIONS}
    log(f"table height {table:.4f} m; x range {x_range}; push-end palm y {push_y}")
    best = None
    for size in sizes:
        sim = PhysicsSim(SceneConstants(size, table, dict(FAR)))
        log(f"  cube edge {size:.3f} m (top at {table + size:.4f} m)")
        placement, worst = {}, (0, np.inf)
        for p in POSITIONS:
            # pulls first: they fail most often, and a failed action ends a cell's replays
            own = {c: refs[c] for c in sorted(refs, key=lambda c: not c.startswith("PULL"))
                   if c.split("-")[1] == p}
            # the other positions' actions, and the rest pose every recording starts from
            foreign = [t for c, t in refs.items() if c.split("-")[1] != p] + [refs["PUSH-L"][:1]]
            score, xy, moves = place(sim, p, own, foreign, x_range, round(push_y[p], 2), log)
            placement[p] = xy
            worst = (worst[0] + score[0], min(worst[1], score[1]))
        log(f"  -> {worst[0]} of 12 actions move their cube >= {100 * MOVE_OK:.0f} cm; "
            f"smallest move {100 * worst[1]:.1f} cm")
        if best is None or worst > best[0]:
            best = (worst, size, placement)
    worst, size, placement = best
    constants = SceneConstants(size, table, placement)
    sim = PhysicsSim(constants)
    reference = {}
    for code, traj in refs.items():
        verdict = verdict_of(sim.replay(traj), code, JudgeConstants(0.0, {}))
        reference[code] = verdict.move
    min_move = MOVE_OK
    judge_constants = JudgeConstants(min_move, reference)
    ok = {code: verdict_of(sim.replay(t), code, judge_constants).successful
          for code, t in refs.items()}
    return {
        "cube_size": size, "table_height": table,
        "cube_xy": {p: list(xy) for p, xy in placement.items()},
        "min_move": min_move,
        "reference_move": {c: round(v, 6) for c, v in reference.items()},
        "recorded_successful": ok,
        "provenance": {
            "script": "benchmarks/sim_calibrate.py", "clant": str(clant),
            "mujoco": mujoco.__version__, "cube_sizes_tried": list(sizes),
            "own_actions_moving_ok": int(worst[0]), "smallest_own_move_m": round(float(worst[1]), 5),
            "command": " ".join(["python", "benchmarks/sim_calibrate.py", *sys.argv[1:]]),
            "date_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime()),
        },
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--clant", default=_default_clant(), help="CLANT directory")
    parser.add_argument("--out", default=str(ROOT / "crossllm" / "sim" / "calibration.json"))
    parser.add_argument("--sizes", type=float, nargs="*", default=list(CUBE_SIZES),
                        help="cube edges to try (m)")
    parser.add_argument("--force", action="store_true", help="write even if a recorded "
                        "trajectory is not successful")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    result = calibrate(args.clant, tuple(args.sizes), log=lambda s: print(s, flush=True))
    failed = [c for c, ok in result["recorded_successful"].items() if not ok]
    print(json.dumps(result, indent=1))
    print(f"calibration took {time.perf_counter() - start:.0f} s")
    if failed and not args.force:
        print(f"not written: recorded trajectories not successful: {failed}", file=sys.stderr)
        return 1
    Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
