"""Compare two sets of prior checkpoints tensor by tensor (a `make prior` rebuild against
the shipped files).

Usage: python scripts/compare_priors.py OLD_DIR NEW_DIR
(each holding prior_default.pt, prior_pca.pt, prior_gmm.pt, e.g. a copy of
src/handmotion/assets/ taken before `make prior` and the assets after it).

Prints, per checkpoint: whether every state_dict tensor is bit-identical, the largest
absolute difference, the recorded validation error and the recorded provenance (command,
data hash, code version) of each side. docs/prior.md records its latest output.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from handmotion.prior.loading import SHIPPED_PRIORS


def compare(old: Path, new: Path) -> None:
    a = torch.load(old, map_location="cpu", weights_only=True)
    b = torch.load(new, map_location="cpu", weights_only=True)
    sa, sb = a["state_dict"], b["state_dict"]
    if sa.keys() != sb.keys():
        print(f"{new.name}: different tensors: {sorted(set(sa) ^ set(sb))}")
        return
    identical = all(torch.equal(sa[k], sb[k]) for k in sa)
    largest = max(float((sa[k].double() - sb[k].double()).abs().max()) for k in sa)
    print(f"{new.name}: {len(sa)} tensors, bit-identical: {identical}, largest |difference|: {largest:.3g}")
    for side, ckpt in (("old", a), ("new", b)):
        built = ckpt["extra"].get("provenance", {})
        print(f"  {side}: val {ckpt['extra'].get('val')}, data sha256 {built.get('data_sha256')}, "
              f"code {built.get('code_version')}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("old", type=Path)
    parser.add_argument("new", type=Path)
    args = parser.parse_args()
    for file_name in dict.fromkeys(SHIPPED_PRIORS.values()):  # several names share a file
        compare(args.old / file_name, args.new / file_name)


if __name__ == "__main__":
    main()
