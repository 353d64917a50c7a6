"""The paper's comparison sweep: methods × tasks × seeds as one Hydra multirun, then tables.

    python launch/sweep.py                               # smoke preset, submitit_local
    python launch/sweep.py --preset quick --seeds 0,1,2 --launcher joblib
    python launch/sweep.py --methods bc,bco --tasks coffee -- algorithm.eval.trials=4
    python launch/sweep.py --launcher submitit_slurm -- hydra.launcher.partition=gpu

Steps: (1) warm the shared, cached pipeline phases (``launch/job.py job=warm``: collect,
translator, world model) once per task and seed, one after another,
so parallel jobs never race to build the same cache entry; (2) run
``launch/job.py -m method=... task=... seed=... preset=... +launcher=<launcher>`` (the
``avid-rl`` config; ``--entry avid-rl`` uses the main job itself) into the sweep
folder (one run folder per override combination, ``hydra.job.override_dirname``);
(3) ``launch/aggregate.py`` on it (Tables I and II as markdown + CSV, a bar plot).
Jobs get ``++method.raise_errors=false``: a failing method writes a ``failed`` results.json
and returns, so it neither stops the sweep nor gets sibling jobs cancelled.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import aggregate  # noqa: E402

METHODS = ("avid", "bc", "bco", "full_video", "pixel_space", "tcn")
TASKS = ("coffee", "cup_retrieval")
LAUNCHERS = ("basic", "joblib", "submitit_local", "submitit_slurm", "ray")
# Ray runs the jobs itself (one Ray task per job, see run_on_ray), not through
# hydra-ray-launcher: its 1.2.2 pins cloudpickle<3, which joblib 1.6 (the joblib
# launcher's dependency) refuses, so the two launchers cannot be installed together.
RAY = "ray"


def _csv(value: str) -> list[str]:
    items = [v.strip() for v in value.split(",") if v.strip()]
    if not items:
        raise argparse.ArgumentTypeError("empty list")
    return items


ENTRIES = ("job", "avid-rl")


def avid_rl_command(entry: str = "job") -> list[str]:
    """The job entry point: ``launch/job.py`` (dispatches on ``method.name``), or the
    main job ``avid-rl`` itself (``python -m avid_rl.cli``)."""
    if entry == "job":
        return [sys.executable, str(HERE / "job.py")]
    if entry == "avid-rl":
        return [sys.executable, "-m", "avid_rl.cli"]
    raise ValueError(f"unknown entry {entry!r}; choose one of {ENTRIES}")


def build_commands(methods: Sequence[str], tasks: Sequence[str], seeds: Sequence[str],
                   preset: str, launcher: str, sweep_dir: Path, overrides: Sequence[str],
                   warm: bool = True, entry: str = "job") -> tuple[list[list[str]], list[str]]:
    """(warm-up commands, the multirun command) for the sweep."""
    unknown = sorted(set(methods) - set(METHODS))
    if unknown:
        raise ValueError(f"unknown methods {unknown}; choose from {METHODS}")
    if launcher not in LAUNCHERS:
        raise ValueError(f"unknown launcher {launcher!r}; choose one of {LAUNCHERS}")
    base = avid_rl_command(entry)
    pre = []
    if warm:
        # job=warm builds collect + translator + world model; the avid-rl entry warms
        # only collect (as it always has)
        job = "warm" if entry == "job" else "collect"
        for task in tasks:
            for seed in seeds:
                run_dir = sweep_dir / ".warm" / f"{task}-seed{seed}"
                pre.append([*base, f"job={job}", f"task={task}", f"seed={seed}",
                            f"preset={preset}", f"hydra.run.dir={run_dir}", *overrides])
    if launcher == RAY:  # one command per job, run as Ray tasks (run_on_ray)
        jobs = []
        for method in methods:
            for task in tasks:
                for seed in seeds:
                    name = f"method={method},seed={seed},task={task}"  # Hydra's override_dirname
                    jobs.append([*base, f"method={method}", f"task={task}", f"seed={seed}",
                                 f"preset={preset}", f"hydra.run.dir='{sweep_dir / name}'",
                                 "++method.raise_errors=false", *overrides])
        return pre, jobs
    multirun = [*base, "-m", f"method={','.join(methods)}", f"task={','.join(tasks)}",
                f"seed={','.join(seeds)}", f"preset={preset}", f"+launcher={launcher}",
                f"hydra.sweep.dir={sweep_dir}",
                "hydra.job.config.override_dirname.exclude_keys=[launcher,method.raise_errors]",
                "++method.raise_errors=false", *overrides]
    return pre, multirun


def run_on_ray(jobs: Sequence[Sequence[str]], env: dict[str, str],
               address: str | None = None, cpus_per_job: int = 1) -> int:
    """Run each job command as a Ray task (a fresh worker process per job: MuJoCo and EGL
    state are per process) on a local Ray (``address=None``) or a running cluster
    (``"auto"`` or ``ray://host:10001``); the highest exit code."""
    import ray

    ray.init(address=address, include_dashboard=False, log_to_driver=False,
             **({} if address else {"num_cpus": max(1, available_cpus())}))
    try:
        @ray.remote(num_cpus=cpus_per_job, max_calls=1)
        def run(cmd: list[str], job_env: dict[str, str]) -> int:
            return subprocess.call(cmd, env=job_env)

        side_by_side = max(1, int(ray.cluster_resources().get("CPU", 1)) // cpus_per_job)
        job_env = {**env, "AVID_RL_PARALLEL_JOBS": str(min(side_by_side, len(jobs)))}
        codes = ray.get([run.remote(list(cmd), job_env) for cmd in jobs])
    finally:
        ray.shutdown()
    return max(codes, default=0)


def available_cpus() -> int:
    from avid_rl.threads import available_cpus as cpus

    return cpus()


def parallel_jobs(launcher: str) -> int:
    """How many jobs ``launcher`` runs side by side (its yaml's ``n_jobs``; 1 otherwise)."""
    from omegaconf import OmegaConf

    from avid_rl import config_dir

    path = Path(config_dir()) / "launcher" / f"{launcher}.yaml"
    if not path.is_file():
        return 1
    n = OmegaConf.select(OmegaConf.load(path), "hydra.launcher.n_jobs", default=None)
    return max(1, int(n)) if isinstance(n, int) else 1


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="Arguments after -- are passed to every avid-rl job.")
    ap.add_argument("--methods", type=_csv, default=list(METHODS))
    ap.add_argument("--tasks", type=_csv, default=list(TASKS))
    ap.add_argument("--seeds", type=_csv, default=["0"])
    ap.add_argument("--preset", default="smoke", help="smoke | quick | long | paper")
    ap.add_argument("--launcher", default="submitit_local", choices=LAUNCHERS)
    ap.add_argument("--sweep-dir", type=Path, default=None,
                    help="default: outputs/sweeps/<preset>-<timestamp>")
    ap.add_argument("--entry", default="job", choices=ENTRIES,
                    help="job: launch/job.py (default); avid-rl: the main job's own dispatch")
    ap.add_argument("--no-warm", action="store_true", help="skip warming the shared phases")
    ap.add_argument("--allow-failures", action="store_true",
                    help="exit 0 even if some runs failed (they are in the tables either way)")
    ap.add_argument("--dry-run", action="store_true", help="print the commands only")
    ap.add_argument("--ray-address", default=None,
                    help="--launcher ray: a running cluster ('auto', 'ray://host:10001'); "
                         "default: a local Ray on this machine")
    ap.add_argument("overrides", nargs="*", help="extra Hydra overrides for every job")
    args = ap.parse_args(argv)
    sweep_dir = (args.sweep_dir or Path("outputs/sweeps") /
                 f"{args.preset}-{time.strftime('%Y-%m-%d_%H-%M-%S')}").resolve()
    pre, multirun = build_commands(args.methods, args.tasks, args.seeds, args.preset,
                                   args.launcher, sweep_dir, args.overrides, not args.no_warm,
                                   args.entry)
    jobs = multirun if args.launcher == RAY else [multirun]
    if args.dry_run:
        for cmd in [*pre, *jobs]:
            print(" ".join(cmd))
        return 0
    env = dict(os.environ)
    # parallel jobs share the CPUs: each job's threads = available CPUs / jobs side by side
    env.setdefault("AVID_RL_PARALLEL_JOBS", str(parallel_jobs(args.launcher)))
    env.setdefault("HYDRA_FULL_ERROR", "1")
    for cmd in pre:
        print("+", " ".join(cmd), flush=True)
        rc = subprocess.call(cmd, env=env)
        if rc:
            print(f"sweep: warming the cache failed (exit {rc}); jobs would fail too",
                  file=sys.stderr)
            return rc
    if args.launcher == RAY:
        print(f"+ {len(jobs)} jobs as Ray tasks", flush=True)
        rc = run_on_ray(jobs, env, address=args.ray_address)
    else:
        print("+", " ".join(multirun), flush=True)
        rc = subprocess.call(multirun, env=env)
    if rc:
        print(f"sweep: the multirun exited with {rc}; aggregating what it left",
              file=sys.stderr)
    try:
        summary = aggregate.aggregate(sweep_dir)
    except FileNotFoundError as err:
        print(f"sweep: nothing to aggregate: {err}", file=sys.stderr)
        return rc or 2
    print(summary["table2"])
    print(summary["table1"])
    print(f"{summary['runs']} runs, {summary['failed']} failed -> {summary['out_dir']}")
    if summary["failed"] and not args.allow_failures:
        return rc or 1
    return rc


if __name__ == "__main__":
    sys.exit(main())
