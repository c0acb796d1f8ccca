#!/usr/bin/env python3
"""Writes the backbone weight fixtures: torchvision-keyed ResNet state dicts at base width 2
(torchvision: 64), filled with seeded random values, so the loader's key mapping is tested without
torch or a download.

- fixtures/resnet50_w2_torchvision.safetensors  (bottleneck blocks; safetensors)
- fixtures/resnet18_w2_torchvision.pth          (basic blocks; PyTorch's zip format as torch.save
                                                 writes it, produced here without torch)

Both hold exactly torchvision's keys and layouts: conv weights [out, in, kh, kw] without bias;
BatchNorm weight, bias, running_mean, running_var and an int64 num_batches_tracked; the fc head
(with 10 classes instead of 1000, since the loader skips it anyway).

Usage: python3 scripts/make_resnet_fixture.py   (needs the PyPI packages numpy and safetensors)
"""
import collections
import io
import pickle
import sys
import types
import zipfile
from pathlib import Path

import numpy as np
from safetensors.numpy import save_file

WIDTH = 2
FC_CLASSES = 10
FIXTURES = Path(__file__).resolve().parent.parent / "fixtures"


def state_dict(blocks, bottleneck, seed):
    """torchvision's ResNet state dict layout for the given stage lengths and block type."""
    rng = np.random.default_rng(seed)
    sd = collections.OrderedDict()

    def conv(name, out_c, in_c, k):
        sd[f"{name}.weight"] = rng.standard_normal((out_c, in_c, k, k), dtype=np.float32)

    def bn(name, c):
        sd[f"{name}.weight"] = rng.uniform(0.5, 1.5, c).astype(np.float32)
        sd[f"{name}.bias"] = rng.standard_normal(c, dtype=np.float32)
        sd[f"{name}.running_mean"] = rng.standard_normal(c, dtype=np.float32)
        sd[f"{name}.running_var"] = rng.uniform(0.5, 2.0, c).astype(np.float32)
        sd[f"{name}.num_batches_tracked"] = np.array(1000, dtype=np.int64)

    expansion = 4 if bottleneck else 1
    conv("conv1", WIDTH, 3, 7)
    bn("bn1", WIDTH)
    in_c = WIDTH
    for stage, n in enumerate(blocks):
        planes = WIDTH << stage
        for b in range(n):
            p = f"layer{stage + 1}.{b}"
            if bottleneck:
                conv(f"{p}.conv1", planes, in_c, 1)
                bn(f"{p}.bn1", planes)
                conv(f"{p}.conv2", planes, planes, 3)
                bn(f"{p}.bn2", planes)
                conv(f"{p}.conv3", planes * expansion, planes, 1)
                bn(f"{p}.bn3", planes * expansion)
            else:
                conv(f"{p}.conv1", planes, in_c, 3)
                bn(f"{p}.bn1", planes)
                conv(f"{p}.conv2", planes, planes, 3)
                bn(f"{p}.bn2", planes)
            if b == 0 and (stage > 0 or in_c != planes * expansion):
                conv(f"{p}.downsample.0", planes * expansion, in_c, 1)
                bn(f"{p}.downsample.1", planes * expansion)
            in_c = planes * expansion
    sd["fc.weight"] = rng.standard_normal((FC_CLASSES, in_c), dtype=np.float32)
    sd["fc.bias"] = rng.standard_normal(FC_CLASSES, dtype=np.float32)
    return sd


def fake_torch():
    """Stand-ins for the torch globals a state-dict pickle names, so pickle can refer to them."""
    torch = types.ModuleType("torch")
    utils = types.ModuleType("torch._utils")

    def _rebuild_tensor_v2(*args):
        raise RuntimeError("only for pickling")

    _rebuild_tensor_v2.__module__ = "torch._utils"
    _rebuild_tensor_v2.__qualname__ = "_rebuild_tensor_v2"
    utils._rebuild_tensor_v2 = _rebuild_tensor_v2
    storages = {}
    for name in ("FloatStorage", "LongStorage"):
        cls = type(name, (), {"__module__": "torch"})
        setattr(torch, name, cls)
        storages[name] = cls
    torch._utils = utils
    sys.modules["torch"] = torch
    sys.modules["torch._utils"] = utils
    return _rebuild_tensor_v2, storages


def save_pth(sd, path):
    """torch.save's zip layout: archive/data.pkl (protocol 2), archive/data/<key>, version."""
    rebuild, storages = fake_torch()

    class Storage:
        def __init__(self, key, cls, numel):
            self.key, self.cls, self.numel = key, cls, numel

    class Tensor:
        def __init__(self, key, array):
            self.key, self.array = key, array

        def __reduce__(self):
            cls = storages["LongStorage" if self.array.dtype == np.int64 else "FloatStorage"]
            shape = tuple(self.array.shape)
            stride = tuple(s // self.array.itemsize for s in self.array.strides)
            storage = Storage(self.key, cls, self.array.size)
            return rebuild, (storage, 0, shape, stride, False, collections.OrderedDict())

    class Pickler(pickle.Pickler):
        def persistent_id(self, obj):
            if isinstance(obj, Storage):
                return ("storage", obj.cls, obj.key, "cpu", obj.numel)
            return None

    tensors = collections.OrderedDict(
        (name, Tensor(str(i), np.ascontiguousarray(a))) for i, (name, a) in enumerate(sd.items())
    )
    buf = io.BytesIO()
    Pickler(buf, protocol=2).dump(tensors)
    entries = [("archive/data.pkl", buf.getvalue()), ("archive/byteorder", b"little")]
    entries += [(f"archive/data/{t.key}", t.array.tobytes()) for t in tensors.values()]
    entries.append(("archive/version", b"3\n"))
    with zipfile.ZipFile(path, "w", zipfile.ZIP_STORED) as z:
        for name, data in entries:
            # A fixed timestamp keeps the file byte-identical from run to run.
            z.writestr(zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0)), data)


def main():
    FIXTURES.mkdir(parents=True, exist_ok=True)
    r50 = FIXTURES / "resnet50_w2_torchvision.safetensors"
    save_file(state_dict([3, 4, 6, 3], True, 20240521), str(r50))
    r18 = FIXTURES / "resnet18_w2_torchvision.pth"
    save_pth(state_dict([2, 2, 2, 2], False, 20240522), r18)
    for p in (r50, r18):
        print(f"{p.name}: {p.stat().st_size} bytes")


if __name__ == "__main__":
    main()
