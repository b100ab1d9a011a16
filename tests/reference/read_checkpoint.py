"""Reads an episodic checkpoint from Python (see docs/checkpoint-format.md).

usage: read_checkpoint.py CHECKPOINT.pt [OUT.ept]

Prints format, version, step and the options JSON, one per line; with OUT,
also writes every weight (under its C++ name) to an EPT1 tensor file.
"""

import os
import sys

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import reference_model as ref  # noqa: E402


def weights(module, prefix=""):
    """The weights of a loaded checkpoint, named like the C++ parameters."""
    out = {}
    for name, t in module.named_parameters(prefix=prefix.rstrip(".")):
        out[name] = t
    for name, t in module.named_buffers(prefix=prefix.rstrip(".")):
        out[name] = t
    return out


def main():
    ck = torch.jit.load(sys.argv[1], map_location="cpu")
    print(ck.format)
    print(ck.version)
    print(ck.step)
    print(ck.options_json)
    if len(sys.argv) > 2:
        ref.write_tensors(sys.argv[2], weights(ck.model))


if __name__ == "__main__":
    main()
