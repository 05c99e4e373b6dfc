#!/usr/bin/env python3
"""Side by side: our forward RGB solve against SciPy's bicgstab on the dense exported matrix.

Usage: python3 benches/scipy_forward.py [SCENE] [--binary PATH] [--repeats N] [--operator KIND]

Exports SCENE (default scenes/corner.ron) with `interreflect export` (the dense
form_factors.npy), times `scipy.sparse.linalg.bicgstab` on (I - diag(r) F) B = E for the
three channels at relative tolerance 1e-6 (float32 matrix, as exported, so SciPy reads the
fewest bytes it can), then runs `interreflect bench --json` on the same scene and prints both
medians and their ratio. Needs numpy and scipy.
"""

import argparse
import json
import pathlib
import subprocess
import tempfile
import time

import numpy as np
from scipy.sparse.linalg import bicgstab


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scene", nargs="?", default="scenes/corner.ron")
    parser.add_argument("--binary", default="target/release/interreflect")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--operator", default=None, help="dense or compressed")
    args = parser.parse_args()

    with tempfile.TemporaryDirectory() as out:
        subprocess.run(
            [args.binary, "export", args.scene, "--out", out, "--operator", "dense"],
            check=True,
            stdout=subprocess.DEVNULL,
        )
        f = np.load(pathlib.Path(out) / "form_factors.npy")
    n = f.shape[0]
    scene_text = pathlib.Path(args.scene).read_text()
    r_max = 0.8
    for line in scene_text.splitlines():
        if "r_max" in line:
            r_max = float(line.split("(")[1].split(",")[0])
            break
    reflectance = np.full(n, r_max, dtype=np.float32)
    a = np.eye(n, dtype=np.float32) - reflectance[:, None] * f
    x = np.arange(n)
    # The bench's right-hand side: the emission that shows a gradient target.
    targets = [0.2 + 0.6 * ((x * (c + 1)) % 97) / 97.0 for c in range(3)]
    rhs = [(a @ t.astype(np.float32)).astype(np.float32) for t in targets]

    times = []
    iterations = 0
    for _ in range(args.repeats):
        start = time.perf_counter()
        for b in rhs:
            count = [0]

            def step(_):
                count[0] += 1

            solution, info = bicgstab(a, b, rtol=1e-6, atol=0.0, callback=step)
            assert info == 0, f"bicgstab did not converge ({info})"
        times.append((time.perf_counter() - start) * 1e3)
        iterations = count[0]
    scipy_ms = float(np.median(times))

    command = [args.binary, "bench", args.scene, "--json", "--repeats", str(args.repeats)]
    if args.operator:
        command += ["--operator", args.operator]
    ours = json.loads(subprocess.run(command, check=True, capture_output=True).stdout)
    ratio = ours["forward_rgb_ms"] / scipy_ms
    print(f"scene {args.scene}: {n} patches")
    print(f"scipy bicgstab (float32 dense, rtol 1e-6, 3 channels): {scipy_ms:.1f} ms median of {args.repeats} ({iterations} iterations)")
    print(
        f"interreflect forward RGB ({ours['operator']['kind']} operator): {ours['forward_rgb_ms']:.1f} ms "
        f"({ours['forward_iterations']} iterations); operator built in {ours['form_factors_ms']:.1f} ms"
    )
    print(f"ratio {ratio:.3f}")


if __name__ == "__main__":
    main()
