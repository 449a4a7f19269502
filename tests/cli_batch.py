"""Run many `bone-dolfinx` command lines in one process (the refusal tests: importing dolfinx once, not once
per case, was ~1 s of each of their ~70 subprocesses).

`python3 tests/cli_batch.py JOBS.json RESULTS.json`: JOBS is a list of {"cwd": DIR, "argv": [...]}; for each,
in its cwd, `bone_dolfinx.cli.main(argv)` runs as `python -m bone_dolfinx` would run it — its return value or
SystemExit code is the exit status, an exception escaping it is status 1 with its traceback on stderr (what
the interpreter would print) — with the file descriptors 1 and 2 redirected to files, so that what C
libraries print counts too. RESULTS gets [{"returncode", "stdout", "stderr"}] in the jobs' order.
"""

import json
import os
import sys
import tempfile
import traceback


def _run(job) -> dict:
    from bone_dolfinx.cli import main

    here = os.getcwd()
    saved = os.dup(1), os.dup(2)
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        sys.stdout.flush(), sys.stderr.flush()
        os.dup2(out.fileno(), 1), os.dup2(err.fileno(), 2)
        try:
            os.chdir(job["cwd"])
            code = main(job["argv"])
        except SystemExit as stop:
            code = stop.code if isinstance(stop.code, int) else (0 if stop.code is None else 1)
            if stop.code is not None and not isinstance(stop.code, int):
                print(stop.code, file=sys.stderr)
        except BaseException:  # noqa: BLE001 - what the interpreter would do with it
            traceback.print_exc()
            code = 1
        finally:
            sys.stdout.flush(), sys.stderr.flush()
            os.dup2(saved[0], 1), os.dup2(saved[1], 2)
            os.chdir(here)
        out.seek(0), err.seek(0)
        return {"returncode": code, "stdout": out.read(), "stderr": err.read()}


if __name__ == "__main__":
    jobs = json.loads(open(sys.argv[1]).read())
    results = [_run(job) for job in jobs]
    with open(sys.argv[2], "w") as f:
        json.dump(results, f)
