"""Run benchmarks, print their figures and record them for the docs (``bench/results.py``):

python -m bench              every benchmark but the long learning studies
python -m bench NAME [NAME…] those named (``python -m bench --list`` names them)
python -m bench --all        every one (about two hours on 2 cores)
"""

from __future__ import annotations

import sys

from bench.results import as_text, benches, run


def main(arguments: list[str]) -> None:
    known = benches()
    if arguments == ["--list"]:
        for bench in known.values():
            print(f"{bench.name:<18} {bench.title}{'  (long)' if bench.long else ''}")
        return
    unknown = [name for name in arguments if name not in known and name != "--all"]
    if unknown:
        raise SystemExit(f"unknown benchmarks {unknown}: `python -m bench --list` names them")
    if "--all" in arguments:
        chosen = list(known.values())
    elif arguments:
        chosen = [known[name] for name in arguments]
    else:
        chosen = [bench for bench in known.values() if not bench.long]
    for bench in chosen:
        print(as_text(run(bench)), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
