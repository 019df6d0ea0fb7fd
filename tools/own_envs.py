"""ManiSkill's own Panda envs, driven from their cameras: success, keypoint error, makespan.

Runs the shipped task files for ManiSkill's registered cube/tabletop envs (the fixed table
:data:`CASES`: env id, task file, each actor's colour, step limit) once per seed and
segmenter, each episode one ``goc run`` subprocess writing its run directory under
``--out``, and prints a Markdown table: per env, task and segmenter the successes, the mean
keypoint error (mean over seeds, and their range) [mm], the makespan range of the successful
seeds [s], and each failed seed with the ``reason`` from its ``metrics.json``.
``docs/maniskill.md`` ("ManiSkill's own envs from the cameras") carries its output.

Segmenters: ``color`` (``perception=rgbd perception.segmenter=color`` with the case's
colours), ``sim`` (the simulator's segmentation masks) and ``truth`` (ground-truth
keypoints, no cameras).

Usage::

    python tools/own_envs.py --out /tmp/own_envs [--seeds 0-4] [--jobs 2]
        [--segmenters color,sim] [--envs PushCube-v1,stack_cube] [--resume]
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

SEGMENTERS = ("color", "sim", "truth")
"""What the episodes' keypoints come from (see the module docstring)."""


@dataclass(frozen=True)
class Case:
    """One env and the task file that drives it.

    Attributes:
        env: The registered ManiSkill env id.
        task: The shipped task file (``tasks/<task>.yaml``).
        colors: ``(actor name, colour)`` pairs (palette names) for
            ``perception.segmenter=color``, taken from the env's source.
        steps: ``env.max_episode_steps`` (the envs' defaults, 50-250, are shorter than
            the tasks).
        flat: The scene has a target lying flat on the table (a red/white disc): the
            colour segmenter then keeps pixels at the table's height too
            (``min_height: 0``; by default it drops what lies flat on the table).
    """

    env: str
    task: str
    colors: tuple[tuple[str, str], ...] = ()
    steps: int = 200
    flat: bool = False


CASES: tuple[Case, ...] = (
    Case("StackCube-v1", "stack_cube", (("cubeA", "red"), ("cubeB", "green")), 200),
    Case(
        "StackPyramid-v1",
        "stack_pyramid",
        (("cubeA", "red"), ("cubeB", "green"), ("cubeC", "blue")),
        400,
    ),
    Case("PickCube-v1", "pick_cube", (("cube", "red"), ("goal_site", "green")), 150),
    Case("PushCube-v1", "push_cube", (("cube", "blue"), ("goal_region", "red")), 150, flat=True),
    Case("PullCube-v1", "pull_cube", (("cube", "blue"), ("goal_region", "red")), 150, flat=True),
    Case("PlaceSphere-v1", "place_sphere", (("sphere", "blue"), ("bin", "grey")), 150),
    Case(
        "TwoRobotPickCube-v1",
        "two_robot_pick_cube",
        (("cube", "red"), ("goal_site", "green")),
        300,
    ),
    Case(
        "TwoRobotStackCube-v1",
        "two_robot_stack_cube",
        (("cubeA", "blue"), ("cubeB", "green"), ("goal_region", "red")),
        400,
        flat=True,
    ),
    Case(
        "TwoRobotStackCube-v1",
        "two_robot_stack_cube_lift_first",
        (("cubeA", "blue"), ("cubeB", "green"), ("goal_region", "red")),
        500,
        flat=True,
    ),
    Case(
        "TwoRobotStackCube-v1",
        "two_robot_stack_cube_distance",
        (("cubeA", "blue"), ("cubeB", "green"), ("goal_region", "red")),
        500,
        flat=True,
    ),
)


def parse_seeds(text: str) -> list[int]:
    """``"0-4"``, ``"0,3,7"`` or ``"0-2,5"`` -> the seeds, in order, without repeats."""
    seeds: list[int] = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        lo, sep, hi = part.partition("-")
        span = range(int(lo), int(hi) + 1) if sep else [int(lo)]
        seeds.extend(s for s in span if s not in seeds)
    if not seeds:
        raise argparse.ArgumentTypeError(f"no seeds in {text!r}")
    return seeds


def parse_list(text: str, valid: Sequence[str] | None = None) -> list[str]:
    """A comma-separated list; with ``valid``, every item must be one of them."""
    items = [s.strip() for s in text.split(",") if s.strip()]
    bad = [s for s in items if valid is not None and s not in valid]
    if bad:
        raise argparse.ArgumentTypeError(f"unknown {bad}; valid: {', '.join(valid or ())}")
    return items


def overrides(
    case: Case, segmenter: str, seed: int, run_dir: Path, task_dir: Path | None = None
) -> list[str]:
    """The ``goc run`` arguments of one episode (the task by name, or from ``task_dir``)."""
    task = case.task if task_dir is None else str(task_dir / f"{case.task}.yaml")
    args = [
        "env=maniskill",
        f"env.id={case.env}",
        f"env.max_episode_steps={case.steps}",
        f"task={task}",
        f"seed={seed}",
        f"hydra.run.dir={run_dir}",
    ]
    if segmenter == "truth":
        return args
    args += ["perception=rgbd", f"perception.segmenter={segmenter}"]
    if segmenter == "color":
        colours = ", ".join(f"{k}: {v}" for k, v in case.colors)
        args.append(f"perception.colors={{{colours}}}")
        if case.flat:
            args.append("perception.segmenter_params={min_height: 0.0}")
    return args


@dataclass(frozen=True)
class Job:
    """One episode: a case, a segmenter, a seed, and where its run directory goes."""

    case: Case
    segmenter: str
    seed: int
    run_dir: Path


def run_job(
    job: Job, goc: str, timeout: float, resume: bool, task_dir: Path | None = None
) -> dict[str, Any]:
    """Run one episode (or, with ``resume``, read the one already there); its metrics."""
    metrics = job.run_dir / "metrics.json"
    if not (resume and metrics.is_file()):
        job.run_dir.mkdir(parents=True, exist_ok=True)
        args = overrides(job.case, job.segmenter, job.seed, job.run_dir, task_dir)
        cmd = [goc, "run", *args]
        log = job.run_dir / "own_envs.log"
        with log.open("w") as out:
            out.write(" ".join(cmd) + "\n")
            out.flush()
            try:
                subprocess.run(
                    cmd,
                    cwd=job.run_dir,
                    stdout=out,
                    stderr=subprocess.STDOUT,
                    timeout=timeout,
                    check=False,
                )
            except subprocess.TimeoutExpired:
                return {"success": False, "reason": f"goc run took over {timeout:.0f} s"}
    if not metrics.is_file():
        return {"success": False, "reason": f"no metrics.json (see {job.run_dir}/own_envs.log)"}
    data: dict[str, Any] = json.loads(metrics.read_text())
    return data


def keypoint_error_mm(metrics: dict[str, Any]) -> float | None:
    """The episode's mean keypoint error [mm], if its perception measured one."""
    value = (metrics.get("perception") or {}).get("keypoint_error_mean_m")
    return None if value is None else 1000.0 * float(value)


def span(values: Sequence[float], digits: int) -> str:
    """``"a-b"`` (or ``"a"``) with ``digits`` decimals; ``"-"`` when empty."""
    if not values:
        return "-"
    lo, hi = f"{min(values):.{digits}f}", f"{max(values):.{digits}f}"
    return lo if lo == hi else f"{lo}-{hi}"


def seed_text(seeds: Sequence[int]) -> str:
    """Seeds as ``0-4`` when consecutive, else comma-separated."""
    s = sorted(seeds)
    if len(s) > 1 and s == list(range(s[0], s[-1] + 1)):
        return f"{s[0]}-{s[-1]}"
    return ",".join(map(str, s))


Results = dict[tuple[Case, str], dict[int, dict[str, Any]]]
"""``(case, segmenter) -> seed -> metrics.json``."""


def table(results: Results) -> str:
    """The Markdown table of ``(case, segmenter) -> seed -> metrics``, then the failures."""
    lines = [
        "| env | task | segmenter | seeds | success | keypoint error mean (mm) | makespan (s) |",
        "|---|---|---|---|---|---|---|",
    ]
    failures: list[str] = []
    for (case, segmenter), runs in results.items():
        ok = [s for s, m in runs.items() if m.get("success")]
        errors = [e for m in runs.values() if (e := keypoint_error_mm(m)) is not None]
        error = "-" if not errors else f"{sum(errors) / len(errors):.1f} ({span(errors, 1)})"
        makespans = [float(runs[s]["makespan_s"]) for s in ok if "makespan_s" in runs[s]]
        lines.append(
            f"| `{case.env}` | `{case.task}` | {segmenter} | {seed_text(list(runs))} "
            f"| {len(ok)}/{len(runs)} | {error} | {span(makespans, 1)} |"
        )
        for seed, m in runs.items():
            if not m.get("success"):
                reason = str(m.get("reason") or "no reason given").replace("\n", " ")
                failures.append(f"- `{case.task}`, {segmenter}, seed {seed}: {reason}")
    return "\n".join(lines + (["", *failures] if failures else []))


def default_goc() -> str:
    """The ``goc`` next to this Python (the project's venv), else the one on ``PATH``."""
    here = Path(sys.executable).parent / "goc"
    return str(here) if here.is_file() else (shutil.which("goc") or "goc")


def main(argv: Sequence[str] | None = None) -> int:
    """Run the table's episodes and print the Markdown table."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True, help="where the run dirs go")
    parser.add_argument("--seeds", type=parse_seeds, default=parse_seeds("0-4"))
    parser.add_argument("--jobs", type=int, default=2, help="episodes at once")
    parser.add_argument(
        "--segmenters",
        type=lambda s: parse_list(s, SEGMENTERS),
        default=["color", "sim"],
        help=f"comma-separated, of {', '.join(SEGMENTERS)}",
    )
    parser.add_argument(
        "--envs", type=parse_list, default=None, help="env ids or task names to run (all)"
    )
    parser.add_argument("--goc", default=default_goc(), help="the goc executable")
    parser.add_argument(
        "--task-dir", type=Path, default=None, help="read tasks/<task>.yaml from here"
    )
    parser.add_argument("--timeout", type=float, default=900.0, help="per episode [s]")
    parser.add_argument(
        "--resume", action="store_true", help="reuse run dirs that have a metrics.json"
    )
    args = parser.parse_args(argv)
    cases = [c for c in CASES if args.envs is None or {c.env, c.task} & set(args.envs)]
    if not cases:
        known = sorted({c.env for c in CASES} | {c.task for c in CASES})
        parser.error(f"--envs matches no case; valid: {', '.join(known)}")
    out: Path = args.out.resolve()
    jobs = [
        Job(case, seg, seed, out / case.task / seg / f"seed{seed}")
        for case in cases
        for seg in args.segmenters
        for seed in args.seeds
    ]
    results: Results = {(case, seg): {} for case in cases for seg in args.segmenters}
    task_dir = None if args.task_dir is None else args.task_dir.resolve()
    with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        futures = {
            pool.submit(run_job, j, args.goc, args.timeout, args.resume, task_dir): j for j in jobs
        }
        for future, job in futures.items():
            metrics = future.result()
            results[(job.case, job.segmenter)][job.seed] = metrics
            state = "ok" if metrics.get("success") else "FAILED"
            line = f"{job.case.task} {job.segmenter} seed {job.seed}: {state}"
            print(line, file=sys.stderr, flush=True)  # noqa: T201 (progress)
    print(table(results))  # noqa: T201 (a script's output)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
