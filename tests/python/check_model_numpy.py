"""Recomputes a fitam model's ensemble output from model.safetensors and model.json alone,
in numpy, with PyTorch's conventions (NCHW, Conv2d weights [C_out, C_in, k, k]), and compares
it with what Rust computed (examples/export_reference.rs). Usage: check_model_numpy.py DIR"""
import json
import sys

import numpy as np
from safetensors.numpy import load_file

d = sys.argv[1]
card = json.load(open(f"{d}/model/model.json"))
w = load_file(f"{d}/model/model.safetensors")
ref = json.load(open(f"{d}/reference.json"))
spec = card["spec"]
mean, std = (np.array(v, dtype=np.float32) for v in card["normalization"])

img = np.array(ref["rgb"], dtype=np.float32).reshape(ref["height"], ref["width"], 3)
sw = spec["input_width"]
x = np.stack([img[:, c:c + sw, :] for c in ref["columns"]])  # N, H, W, 3
x = ((x / 255.0 - mean) / std).transpose(0, 3, 1, 2)  # NCHW, as torch would see it

for i, layer in enumerate(spec["layers"]):
    k = layer["kernel"]
    wt, b = w[f"backbone.conv{i}.weight"], w[f"backbone.conv{i}.bias"]
    n, c, h, wd = x.shape
    # nn.Conv2d(c, c_out, k, stride=k): non-overlapping windows.
    p = x.reshape(n, c, h // k, k, wd // k, k)
    x = np.einsum("nciajb,ocab->noij", p, wt) + b[None, :, None, None]
    x = np.maximum(x, 0.0)

n = x.shape[0]
feats = x.mean(axis=3).transpose(0, 2, 1).reshape(n, -1)  # mean over columns, (row, channel)
hw, hb = w["heads.weight"], w["heads.bias"]  # [B, M, G, F], [B, M, G]
logits = np.einsum("nf,bmgf->nbmg", feats, hw) + hb[None]
e = np.exp(logits - logits.max(axis=-1, keepdims=True))
prob = (e / e.sum(axis=-1, keepdims=True)).mean(axis=2)  # [N, B, G]

expected = np.array(ref["probabilities"], dtype=np.float32).reshape(prob.shape)
err = float(np.abs(prob - expected).max())
print(f"{n} slices × {prob.shape[1]} bins × {prob.shape[2]} classes: max |numpy − rust| = {err:.2e}")
if not err < 1e-4:
    sys.exit("mismatch: the weights file and card do not reproduce the model")
