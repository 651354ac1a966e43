"""`python -m graspbench run`: reproduce Table I for a task and method, running whatever stages are missing.

    python -m graspbench run                                  # table1 (the paper's protocol), the shipped DCNN
    python -m graspbench run --task table1-quick              # the same code path reduced: a smoke run
    python -m graspbench run --task table1 --method oracle    # another method
    python -m graspbench run --task table1-quick --hand parallel_gripper --method oracle   # another hand
    python -m graspbench run --method mypkg.mymodule:MyMethod # your own GraspMethod
    python -m graspbench run --backend ray --address auto     # on a Ray cluster (docs/scaleout.md)

    python -m graspbench run --task table1-quick --method oracle --objects apple banana   # a subset
    python -m graspbench run --task path/to/mine.toml --method centroid                   # your own task file

Results: results/<task>/<method>/table1.md (.csv, .json), samples.csv, examples.png, provenance.json,
and a row in results/leaderboard.md; with `--hand H` (another hand than the task file's) under
results/<task>@H/<method>/; a run that is not the task file as written (`--objects`) under
results/<task>~<hash12>/<method>/. Interrupt it any time: the next run resumes.

Exit status: 0; 2 for an error (one line on stderr); 3 when every evaluated sample failed (no table,
no leaderboard row; samples.csv and provenance.json say why). The number of failed samples and the
commonest reasons are always printed.
"""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="reproduce Table I: run the missing stages of a task (default: table1)")
    p.add_argument("--task", default="table1",
                   help="a task name (tasks/NAME.toml) or path (default: table1, the paper's full protocol; "
                        "table1-quick is the reduced smoke task)")
    p.add_argument("--method", default="dcnn",
                   help="dcnn, dcnn:CHECKPOINT, oracle, centroid, random, or package.module:Class (default: dcnn)")
    p.add_argument("--hand", default=None, metavar="HAND",
                   help="run the task with this hand (a folder under assets/hands/, see `hands list`) instead of "
                        "the task's own; results go to results/<task>@<hand>/<method>/ (default: the task's hand)")
    p.add_argument("--objects", nargs="+", default=None, metavar="NAME",
                   help="evaluate only these objects (names from `objects list`); the run is then not the task as "
                        "written: results go to results/<task>~<hash12>/<method>/, the task's folder is not touched")
    p.add_argument("--predict-timeout", type=float, default=None, metavar="SECONDS",
                   help="seconds one predict call may take; past it the sample fails with the reason "
                        "'timed out after N s' and the run goes on (default: [evaluation] predict_timeout, 120)")
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    from graspbench.workunits import add_arguments

    add_arguments(p)
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from graspbench.pipeline import run_available_stages

    # provenance records the explicit command (task and method spelled out; workers do not change results)
    return run_available_stages(task=args.task, method=args.method, workers=args.workers, backend=args.backend,
                                address=args.address, hand=args.hand, objects=args.objects,
                                predict_timeout=args.predict_timeout)
