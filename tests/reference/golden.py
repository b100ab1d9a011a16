"""Golden values for src/model/golden_test.cc.

usage: golden.py OPTIONS_JSON INPUT.ept OUTPUT.ept [ETA]

INPUT holds every parameter of the network under its name plus "clip"
[B, 10, C, H, W]. The network runs in evaluation mode (no dropout, no noise);
OUTPUT receives latent, recon, pred, loss_total, loss_recon, loss_pred and
grad.<name> of every parameter (gradient of loss_total).
"""

import os
import sys

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import reference_model as ref  # noqa: E402


def main():
    opts = ref.Options.from_json_file(sys.argv[1])
    tensors = ref.read_tensors(sys.argv[2])
    eta = float(sys.argv[4]) if len(sys.argv) > 4 else 0.4
    torch.manual_seed(0)
    model = ref.CompositeModel(opts)
    state = {k: v for k, v in tensors.items() if k != "clip"}
    missing, unexpected = model.load_state_dict(state, strict=False)
    if missing or unexpected:
        raise SystemExit(f"parameter names differ: missing {missing}, unexpected {unexpected}")
    model.eval()
    clip = tensors["clip"]
    fi = opts.frames_in
    target_in, target_future = clip[:, :fi], clip[:, fi:fi + opts.frames_out]
    latent, recon, pred = model(target_in)
    total, lr, lp = ref.composite_loss(recon, pred, target_in, target_future, eta)
    total.backward()
    out = {"latent": latent, "recon": recon, "pred": pred,
           "loss_total": total.reshape(1), "loss_recon": lr.reshape(1), "loss_pred": lp.reshape(1)}
    for name, p in model.named_parameters():
        out["grad." + name] = p.grad
    ref.write_tensors(sys.argv[3], out)


if __name__ == "__main__":
    main()
