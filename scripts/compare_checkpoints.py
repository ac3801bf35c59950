"""Whether two runs hold the same networks, tensor for tensor.

    python scripts/compare_checkpoints.py RUN_A RUN_B

One line per network of RUN_A: its best epoch in each run, whether every weight tensor is equal,
and the largest absolute difference. `make reproduce` prints it for the committed run and the
reproduction. Exit status 0 when every network is identical, 1 when one differs or is missing.
"""

from __future__ import annotations

import sys
from pathlib import Path

import torch


def compare(a: Path, b: Path) -> bool:
    same_all = True
    for path in sorted((a / "checkpoints").glob("*.pt")):
        if path.name.endswith(".progress.pt"):
            continue
        other = b / "checkpoints" / path.name
        if not other.is_file():
            print(f"{path.stem:<20} missing in {b}")
            same_all = False
            continue
        x = torch.load(path, weights_only=True)
        y = torch.load(other, weights_only=True)
        keys = x["model"].keys() == y["model"].keys()
        same = keys and all(torch.equal(x["model"][k], y["model"][k]) for k in x["model"])
        diff = (
            max(
                (x["model"][k].float() - y["model"][k].float()).abs().max().item()
                for k in x["model"]
            )
            if keys
            else float("nan")
        )
        print(
            f"{path.stem:<20} epoch {x['epoch']} vs {y['epoch']}, "
            f"{'tensor-identical' if same else 'different'} (max |diff| {diff:.3g})"
        )
        same_all &= same
    return same_all


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__.split("\n\n")[1].strip(), file=sys.stderr)
        return 2
    return 0 if compare(Path(argv[0]), Path(argv[1])) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
