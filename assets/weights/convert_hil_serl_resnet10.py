#!/usr/bin/env python3
"""Converts HIL-SERL's pretrained ResNet-10 parameters into a safetensors file pact loads.

HIL-SERL (and SERL before it) publish their ImageNet ResNet-10 as a pickled Flax parameter tree,
`resnet10_params.pkl`, attached to the rail-berkeley/serl GitHub release `resnet10`; their code
downloads it to ~/.serl/. Its network (`resnetv1-10` in serl_launcher/vision/resnet_v1.py) is a
ResNet with one basic block per stage, GroupNorm with 4 groups after every convolution, and Flax's
"SAME" padding. This script renames its tensors to torchvision's names and transposes the
kernels from Flax's HWIO to PyTorch's OIHW; pact then runs the same network when told the layout:

    python3 convert_hil_serl_resnet10.py ~/.serl/resnet10_params.pkl resnet10_hil_serl.safetensors

    # pact config
    [vision]
    policy_encoder_weights = "/path/to/resnet10_hil_serl.safetensors"
    policy_encoder_layout = "hil_serl"

Needs numpy only when the pickle holds plain numpy arrays and dicts; a pickle of jax arrays or
Flax FrozenDicts needs jax / flax importable to unpickle (run it where HIL-SERL is installed).

The mapping (Flax -> torchvision name):
    conv_init.kernel                 -> conv1.weight            (HWIO -> OIHW)
    norm_init.{scale,bias}           -> bn1.{weight,bias}
    ResNetBlock_<k>.Conv_0.kernel    -> layer<s>.<b>.conv1.weight
    ResNetBlock_<k>.MyGroupNorm_0.*  -> layer<s>.<b>.bn1.*
    ResNetBlock_<k>.Conv_1.kernel    -> layer<s>.<b>.conv2.weight
    ResNetBlock_<k>.MyGroupNorm_1.*  -> layer<s>.<b>.bn2.*
    ResNetBlock_<k>.conv_proj.kernel -> layer<s>.<b>.downsample.0.weight
    ResNetBlock_<k>.norm_proj.*      -> layer<s>.<b>.downsample.1.*
where block k is stage s = k // n + 1, block b = k % n for n blocks per stage (1 for ResNet-10,
2 for resnetv1-18); `output_head` (the ImageNet classifier) is dropped.
"""

import argparse
import json
import pickle
import re
import struct
import sys

import numpy as np

CONV = {"Conv_0": "conv1", "Conv_1": "conv2", "conv_proj": "downsample.0"}
NORM = {"MyGroupNorm_0": "bn1", "MyGroupNorm_1": "bn2", "GroupNorm_0": "bn1", "GroupNorm_1": "bn2", "norm_proj": "downsample.1"}
NORM_PARAMS = {"scale": "weight", "bias": "bias"}


def flatten(tree, prefix=""):
    """A nested mapping of arrays as {"a.b.c": array}."""
    flat = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if hasattr(value, "items"):
            flat.update(flatten(value, name + "."))
        else:
            flat[name] = np.asarray(value, dtype=np.float32)
    return flat


def convert(params):
    """Flax parameter tree -> {torchvision name: float32 array}. Raises ValueError naming any
    tensor it cannot place."""
    if "params" in params and "conv_init" not in params:
        params = params["params"]
    flat = {k: v for k, v in flatten(params).items() if not k.startswith("output_head.")}
    blocks = sorted({int(m.group(1)) for k in flat if (m := re.match(r"ResNetBlock_(\d+)\.", k))})
    if blocks != list(range(len(blocks))) or len(blocks) % 4 != 0 or not blocks:
        raise ValueError(f"expected ResNetBlock_0 .. ResNetBlock_<4n-1>, found blocks {blocks}")
    per_stage = len(blocks) // 4
    out = {}
    for name, value in flat.items():
        parts = name.split(".")
        if parts == ["conv_init", "kernel"]:
            target, value = "conv1.weight", hwio_to_oihw(name, value)
        elif parts[0] == "norm_init" and len(parts) == 2 and parts[1] in NORM_PARAMS:
            target = f"bn1.{NORM_PARAMS[parts[1]]}"
        elif (m := re.fullmatch(r"ResNetBlock_(\d+)", parts[0])) and len(parts) == 3:
            k = int(m.group(1))
            layer = f"layer{k // per_stage + 1}.{k % per_stage}"
            module, param = parts[1], parts[2]
            if module in CONV and param == "kernel":
                target, value = f"{layer}.{CONV[module]}.weight", hwio_to_oihw(name, value)
            elif module in NORM and param in NORM_PARAMS:
                target = f"{layer}.{NORM[module]}.{NORM_PARAMS[param]}"
            else:
                raise ValueError(f"tensor {name}: not a ResNet block's convolution kernel or GroupNorm scale/bias")
        else:
            raise ValueError(f"tensor {name}: not part of HIL-SERL's resnetv1 encoder")
        if target in out:
            raise ValueError(f"tensor {name}: a second tensor for {target}")
        out[target] = np.ascontiguousarray(value, dtype=np.float32)
    for needed in ["conv1.weight", "bn1.weight", "bn1.bias"]:
        if needed not in out:
            raise ValueError(f"no tensor for {needed} (the stem)")
    return out, per_stage


def hwio_to_oihw(name, kernel):
    if kernel.ndim != 4:
        raise ValueError(f"tensor {name}: a convolution kernel has 4 dimensions (HWIO), this one {kernel.shape}")
    return kernel.transpose(3, 2, 0, 1)


def save_safetensors(tensors, path, metadata):
    """The safetensors format by hand (so numpy is the only dependency): an 8-byte little-endian
    header length, a JSON header padded with spaces to 8 bytes, then the raw little-endian data."""
    header, offset = {"__metadata__": metadata}, 0
    for name in sorted(tensors):
        size = tensors[name].nbytes
        header[name] = {"dtype": "F32", "shape": list(tensors[name].shape), "data_offsets": [offset, offset + size]}
        offset += size
    text = json.dumps(header, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 8)
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(text)))
        f.write(text)
        for name in sorted(tensors):
            f.write(tensors[name].astype("<f4").tobytes())


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("params", help="HIL-SERL's resnet10_params.pkl")
    parser.add_argument("out", help="the .safetensors file to write")
    args = parser.parse_args(argv)
    with open(args.params, "rb") as f:
        params = pickle.load(f)
    try:
        tensors, per_stage = convert(params)
    except ValueError as e:
        sys.exit(f"{args.params}: {e}")
    save_safetensors(tensors, args.out, {"format": "pt", "source": "HIL-SERL resnetv1", "pact_layout": "hil_serl"})
    widths = [tensors[f"layer{s}.0.conv1.weight"].shape[0] for s in range(1, 5)]
    print(f"{args.out}: {len(tensors)} tensors, {per_stage} block(s) per stage, widths {widths}")


if __name__ == "__main__":
    main()
