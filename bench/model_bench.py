"""Python peer of bench/model_bench.cc: the reference network of
tests/reference/reference_model.py, eager PyTorch, same batch and threads.

usage: model_bench.py --options OPTIONS.json [--batch 8] [--train-steps 3]
                      [--encode-reps 5] [--threads 2]
Prints one JSON line: {"train_clips_s": ..., "encode_clips_s": ...}.
"""

import argparse
import json
import os
import sys
import time

import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests", "reference"))
import reference_model as ref  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--options", required=True)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--train-steps", type=int, default=3)
    ap.add_argument("--encode-reps", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    o = ref.Options.from_json_file(a.options)
    model = ref.CompositeModel(o)
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    clip = torch.rand(a.batch, o.frames_in + o.frames_out, o.channels, o.image_size, o.image_size)
    tin, tfut = clip[:, :o.frames_in], clip[:, o.frames_in:]

    def step():
        opt.zero_grad()
        _, recon, pred = model(tin)
        total, _, _ = ref.composite_loss(recon, pred, tin, tfut)
        total.backward()
        opt.step()

    train = 0.0
    if a.train_steps > 0:  # 0: encoding only
        model.train()
        step()  # warm-up
        t0 = time.perf_counter()
        for _ in range(a.train_steps):
            step()
        train = a.batch * a.train_steps / (time.perf_counter() - t0)

    model.eval()
    with torch.no_grad():
        model.encode(tin)
        t0 = time.perf_counter()
        for _ in range(a.encode_reps):
            model.encode(tin)
        encode = a.batch * a.encode_reps / (time.perf_counter() - t0)
    print(json.dumps({"train_clips_s": train, "encode_clips_s": encode}))


if __name__ == "__main__":
    main()
