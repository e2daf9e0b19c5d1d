"""Operations per realization-step in the compiled ensemble program, counted in XLA's
optimized HLO: where fusion duplicates work, the count shows it.

Usage:
    python benchmarks/step_ops.py [CONFIG ...]     (default: the paper preset)

For each parameter file (or `paper` for the built-in preset), a child process runs a
100-realization, 10-step ensemble with `--xla_dump_to`, so that XLA writes the block
program (`jit_block`) after optimization. The script then walks the body of the step
loop (the `while` body with the most work) into every fused computation it calls. Each
instruction counts its element count: an `add` on f64[100,3] counts 300. Data movement
(bitcast, broadcast, slice, concatenate, copy, tuple, parameter, constant) does not count.
The total is divided by the block's 100 realizations.

This is a deterministic stand-in for time when comparing two formulations of the same
step on a noisy machine. It counts what the compiled program executes, fused-in copies
included, not the model's arithmetic as written. `docs/aerodynamics.md#cost` uses it.
"""

from __future__ import annotations

import collections
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BLOCK = 100
FREE = {
    "parameter",
    "constant",
    "bitcast",
    "tuple",
    "get-tuple-element",
    "broadcast",
    "reshape",
    "slice",
    "concatenate",
    "iota",
    "copy",
    "transpose",
}
CHILD = """
import sys
import rocket_jax as rj
params = rj.presets.paper() if sys.argv[1] == "paper" else rj.load_params(sys.argv[1])
rj.run_ensemble(params, 100, 0, grid=rj.TimeGrid(dt=1e-3, t_final=0.01),
                output=rj.EnsembleOutput(slice_times=(), keep=()))
"""


def _computations(text: str) -> dict[str, list[str]]:
    computations, current = {}, None
    for line in text.splitlines():
        header = re.match(r"^(?:ENTRY )?%(\S+) ", line)
        if header and line.rstrip().endswith("{"):
            current = header.group(1)
            computations[current] = []
        elif line.startswith("}"):
            current = None
        elif current is not None:
            computations[current].append(line)
    return computations


def _elements(shape: str) -> int:
    dims = re.match(r"\w+\[([\d,]*)\]", shape)
    count = 1
    for d in dims.group(1).split(",") if dims and dims.group(1) else []:
        count *= int(d)
    return count


def _count(computations, name, counter) -> collections.Counter:
    for line in computations[name]:
        match = re.match(r"\s+(?:ROOT )?%\S+ = (\S+) (\S+)\((.*)", line)
        if not match:
            continue
        shape, op, rest = match.groups()
        called = re.findall(r"(?:calls|body|to_apply)=%([\w.\-]+)", rest)
        if op in ("fusion", "while", "call", "conditional"):
            for callee in called:
                _count(computations, callee, counter)
        elif op not in FREE:
            counter[op] += _elements(shape)
    return counter


def step_operations(config: str) -> collections.Counter:
    """Operations per realization in one step of the block program for `config`."""
    with tempfile.TemporaryDirectory() as dump:
        env = dict(os.environ, XLA_FLAGS=f"--xla_dump_to={dump} --xla_dump_hlo_as_text")
        env["JAX_ENABLE_COMPILATION_CACHE"] = "false"  # a cached program is not dumped
        subprocess.run([sys.executable, "-c", CHILD, config], env=env, cwd=ROOT, check=True)
        (path,) = Path(dump).glob("*jit_block.cpu_after_optimizations.txt")
        text = path.read_text()
    computations = _computations(text)
    bodies = set(re.findall(r"while\(.*?body=%([\w.\-]+)", text))
    counts = [_count(computations, body, collections.Counter()) for body in bodies]
    step = max(counts, key=lambda c: sum(c.values()))
    return collections.Counter({op: n / BLOCK for op, n in step.items()})


def main(argv: list[str]) -> None:
    configs = argv or ["paper"]
    print(f"{'config':40s} {'ops':>8s}  largest")
    for config in configs:
        ops = step_operations(config)
        top = ", ".join(f"{op} {n:.0f}" for op, n in ops.most_common(4))
        print(f"{config:40s} {sum(ops.values()):8.0f}  {top}")


if __name__ == "__main__":
    main(sys.argv[1:])
