"""Python PyTorch reference of the episodic composite ConvLSTM network and loss.

An independent, literal implementation of shared spec model.md (and
docs/model.md): it runs the network step by step, one frame at a time, with a
convolution over the concatenation [x ; h] in every ConvLSTM, exactly as the
paper's code does. The C++ implementation (src/model/) runs layer by layer with
split gate convolutions and fused kernels; the golden test checks that both
compute the same values and gradients.

Used by:
  * src/model/golden_test.cc, through golden.py (fixed weights and inputs
    written by the C++ test, values and gradients written back), and
  * bench/model_bench.py (the Python peer of the C++ benchmark).

Parameter names equal the C++ ones (encoder.down0.weight, ...), so a
state_dict moves between the two with no renaming.
"""

import json
import math
import struct

import torch
import torch.nn as nn
import torch.nn.functional as F


class Options:
    """ModelOptions as read from options_to_json (C++)."""

    def __init__(self, d):
        self.name = d["name"]
        self.channels = int(d["channels"])
        self.image_size = int(d["image_size"])
        self.frames_in = int(d["frames_in"])
        self.frames_out = int(d["frames_out"])
        self.stage_channels = [int(c) for c in d["stage_channels"]]
        self.stage_kernels = [int(k) for k in d["stage_kernels"]]
        self.fc_units = int(d["fc_units"])
        self.encoder_dropout = float(d["encoder_dropout"])
        self.decoder_dropout = float(d["decoder_dropout"])
        self.latent_noise = float(d["latent_noise"])
        self.layer_norm_eps = float(d["layer_norm_eps"])
        self.output_activation = d["output_activation"]

    @staticmethod
    def from_json_file(path):
        with open(path) as f:
            return Options(json.load(f))


def _init(w, fan_in, fan_out):
    sigma = math.sqrt(2.6 / (fan_in + fan_out))
    with torch.no_grad():
        nn.init.trunc_normal_(w, 0.0, sigma, -2 * sigma, 2 * sigma)
    return w


class Params(nn.Module):
    """weight (+ bias) of one convolution or transposed convolution."""

    def __init__(self, shape, bias_size=None):
        super().__init__()
        self.weight = nn.Parameter(torch.empty(shape))
        if bias_size is not None:
            self.bias = nn.Parameter(torch.zeros(bias_size))
        else:
            self.bias = None


class LayerNorm2d(nn.Module):
    """Per sample over C*H*W, scale and shift per channel."""

    def __init__(self, channels, eps):
        super().__init__()
        self.weight = nn.Parameter(torch.ones(channels))
        self.bias = nn.Parameter(torch.zeros(channels))
        self.eps = eps

    def forward(self, x):
        mean = x.mean(dim=(1, 2, 3), keepdim=True)
        var = ((x - mean) ** 2).mean(dim=(1, 2, 3), keepdim=True)
        xn = (x - mean) / torch.sqrt(var + self.eps)
        return xn * self.weight.view(1, -1, 1, 1) + self.bias.view(1, -1, 1, 1)


class ConvLSTMCell(nn.Module):
    """z = conv([x ; h]) + b; c' = c*sig(f+1) + sig(i)*tanh(j); h' = tanh(c')*sig(o)."""

    def __init__(self, in_ch, out_ch, k):
        super().__init__()
        self.weight = nn.Parameter(torch.empty(4 * out_ch, in_ch + out_ch, k, k))
        self.bias = nn.Parameter(torch.zeros(4 * out_ch))
        _init(self.weight, (in_ch + out_ch) * k * k, 4 * out_ch * k * k)
        self.out_ch = out_ch
        self.k = k

    def forward(self, x, state):
        """x: [B, Cin, H, W] or None (no input; state must be given)."""
        if state is None:
            b, _, hh, ww = x.shape
            zeros = torch.zeros(b, self.out_ch, hh, ww, device=x.device, dtype=x.dtype)
            state = (zeros, zeros)
        c, h = state
        inp = h if x is None else torch.cat([x, h], dim=1)
        z = F.conv2d(inp, self.weight, self.bias, padding=self.k // 2)
        i, j, f, o = torch.chunk(z, 4, dim=1)
        c = c * torch.sigmoid(f + 1.0) + torch.sigmoid(i) * torch.tanh(j)
        h = torch.tanh(c) * torch.sigmoid(o)
        return c, h


class Encoder(nn.Module):
    def __init__(self, o):
        super().__init__()
        ch, ks = o.stage_channels, o.stage_kernels
        self.stages = len(ch)
        self.p = o.encoder_dropout
        for s in range(self.stages):
            cin = o.channels if s == 0 else ch[s - 1]
            cout = ch[0] if s == 0 else ch[s - 1]
            k = ks[0] if s == 0 else ks[s - 1]
            down = Params((cout, cin, k, k))
            _init(down.weight, cin * k * k, cout * k * k)
            setattr(self, f"down{s}", down)
            setattr(self, f"down{s}_norm", LayerNorm2d(cout, o.layer_norm_eps))
            setattr(self, f"lstm{s}", ConvLSTMCell(cout, ch[s], ks[s]))
            setattr(self, f"lstm{s}_norm", LayerNorm2d(ch[s], o.layer_norm_eps))
        top = o.image_size >> self.stages
        self.fc = Params((o.fc_units, ch[-1], top, top), o.fc_units)
        _init(self.fc.weight, ch[-1] * top * top, o.fc_units)
        self.fc_lstm = ConvLSTMCell(o.fc_units, o.fc_units, 1)

    def forward(self, frames):
        """frames [B, T, C, H, W] -> latent [B, 2F] = [c ; h]."""
        states = [None] * self.stages
        top = None
        for t in range(frames.shape[1]):
            x = frames[:, t]
            for s in range(self.stages):
                down = getattr(self, f"down{s}")
                k = down.weight.shape[2]
                x = F.conv2d(x, down.weight, None, stride=2, padding=k // 2)
                x = F.dropout(F.relu(getattr(self, f"down{s}_norm")(x)), self.p, self.training)
                states[s] = getattr(self, f"lstm{s}")(x, states[s])
                x = F.dropout(getattr(self, f"lstm{s}_norm")(states[s][1]), self.p, self.training)
            x = F.dropout(F.relu(F.conv2d(x, self.fc.weight, self.fc.bias)), self.p, self.training)
            top = self.fc_lstm(x, top)
        c, h = top
        return torch.cat([c.flatten(1), h.flatten(1)], dim=1)


class Decoder(nn.Module):
    def __init__(self, o):
        super().__init__()
        ch, ks = o.stage_channels, o.stage_kernels
        self.stages = len(ch)
        self.fc_units = o.fc_units
        self.p = o.decoder_dropout
        self.sigmoid = o.output_activation == "sigmoid"
        top = o.image_size >> self.stages
        self.fc_lstm = ConvLSTMCell(0, o.fc_units, 1)
        self.fc = Params((o.fc_units, ch[-1], top, top), ch[-1])
        _init(self.fc.weight, o.fc_units, ch[-1] * top * top)
        for s in range(self.stages - 1, -1, -1):
            k = ks[s]
            cin = ch[-1]
            if s < self.stages - 1:
                cin = ch[s + 1]
                up = Params((cin, cin, k, k))
                _init(up.weight, cin * k * k, cin * k * k)
                setattr(self, f"up{s}", up)
                setattr(self, f"up{s}_norm", LayerNorm2d(cin, o.layer_norm_eps))
            setattr(self, f"lstm{s}", ConvLSTMCell(cin, ch[s], k))
            setattr(self, f"lstm{s}_norm", LayerNorm2d(ch[s], o.layer_norm_eps))
        self.out = Params((ch[0], o.channels, ks[0], ks[0]), o.channels)
        _init(self.out.weight, ch[0] * ks[0] ** 2, o.channels * ks[0] ** 2)

    def forward(self, latent, steps):
        b = latent.shape[0]
        fu = self.fc_units
        top = (latent[:, :fu].reshape(b, fu, 1, 1), latent[:, fu:].reshape(b, fu, 1, 1))
        states = [None] * self.stages
        frames = []
        for _ in range(steps):
            top = self.fc_lstm(None, top)
            x = F.dropout(top[1], self.p, self.training)
            x = F.relu(F.conv_transpose2d(x, self.fc.weight, self.fc.bias))
            x = F.dropout(x, self.p, self.training)
            for s in range(self.stages - 1, -1, -1):
                if s < self.stages - 1:
                    up = getattr(self, f"up{s}")
                    k = up.weight.shape[2]
                    x = F.conv_transpose2d(x, up.weight, None, stride=2, padding=k // 2,
                                           output_padding=1)
                    x = F.dropout(F.relu(getattr(self, f"up{s}_norm")(x)), self.p, self.training)
                states[s] = getattr(self, f"lstm{s}")(x, states[s])
                x = F.dropout(getattr(self, f"lstm{s}_norm")(states[s][1]), self.p, self.training)
            k = self.out.weight.shape[2]
            x = F.conv_transpose2d(x, self.out.weight, self.out.bias, stride=2, padding=k // 2,
                                   output_padding=1)
            frames.append(torch.sigmoid(x) if self.sigmoid else F.relu(x))
        return torch.stack(frames, dim=1)


class CompositeModel(nn.Module):
    def __init__(self, o):
        super().__init__()
        self.o = o
        self.encoder = Encoder(o)
        self.decoder_recon = Decoder(o)
        self.decoder_pred = Decoder(o)

    def encode(self, frames):
        return self.encoder(frames)

    def forward(self, frames_in):
        latent = self.encoder(frames_in)
        v = latent
        if self.training and self.o.latent_noise > 0:
            v = v + torch.randn_like(v) * self.o.latent_noise
        return latent, self.decoder_recon(v, self.o.frames_in), self.decoder_pred(v, self.o.frames_out)


def frame_loss(y, x, eta=0.4):
    """Per-frame L = (1-eta)*MSE + eta*GDL, for y, x [B, C, H, W]; mean over the batch."""
    mse = ((x - y) ** 2).mean()
    dvx = x[:, :, 1:, :] - x[:, :, :-1, :]
    dvy = y[:, :, 1:, :] - y[:, :, :-1, :]
    dhx = x[:, :, :, 1:] - x[:, :, :, :-1]
    dhy = y[:, :, :, 1:] - y[:, :, :, :-1]
    gdl = 0.5 * (((dvx.abs() - dvy.abs()) ** 2).mean() + ((dhx.abs() - dhy.abs()) ** 2).mean())
    return (1 - eta) * mse + eta * gdl


def composite_loss(recon, pred, target_in, target_future, eta=0.4):
    """Sums the frame losses over the frames of each decoder: (total, recon, pred)."""
    lr = sum(frame_loss(recon[:, t], target_in[:, t], eta) for t in range(recon.shape[1]))
    lp = sum(frame_loss(pred[:, t], target_future[:, t], eta) for t in range(pred.shape[1]))
    return lr + lp, lr, lp


# ---- the tensor file shared with the C++ golden test -------------------------
# "EPT1", uint32 count, then per tensor: uint32 name length, name (UTF-8),
# uint32 ndim, int64 dims[ndim], float32 data (row-major); little endian.

def read_tensors(path):
    out = {}
    with open(path, "rb") as f:
        data = f.read()
    if data[:4] != b"EPT1":
        raise ValueError(f"{path}: not an EPT1 tensor file")
    pos = 4
    (count,) = struct.unpack_from("<I", data, pos)
    pos += 4
    for _ in range(count):
        (n,) = struct.unpack_from("<I", data, pos)
        pos += 4
        name = data[pos:pos + n].decode()
        pos += n
        (ndim,) = struct.unpack_from("<I", data, pos)
        pos += 4
        dims = struct.unpack_from(f"<{ndim}q", data, pos)
        pos += 8 * ndim
        numel = 1
        for d in dims:
            numel *= d
        t = torch.frombuffer(bytearray(data[pos:pos + 4 * numel]), dtype=torch.float32).clone()
        pos += 4 * numel
        out[name] = t.reshape(dims)
    return out


def write_tensors(path, tensors):
    with open(path, "wb") as f:
        f.write(b"EPT1")
        f.write(struct.pack("<I", len(tensors)))
        for name, t in tensors.items():
            t = t.detach().to(torch.float32).contiguous()
            nb = name.encode()
            f.write(struct.pack("<I", len(nb)))
            f.write(nb)
            f.write(struct.pack("<I", t.dim()))
            f.write(struct.pack(f"<{t.dim()}q", *t.shape))
            f.write(t.numpy().tobytes())
