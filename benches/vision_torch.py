"""The PyTorch eager-CPU baseline for `cargo bench --bench vision`.

Runs the identical frozen backbone burn runs: torchvision's resnet18 layout (or the same with one
basic block per stage, HIL-SERL's ResNet-10) up to the feature map, eval mode, no_grad,
random weights, float32 NCHW input of the given batch and size.

Prints one line: `images_per_s <float>`.
"""

import argparse
import time

import torch
from torchvision.models.resnet import BasicBlock, ResNet


def backbone(blocks):
    net = ResNet(BasicBlock, blocks).eval()
    net.fc = torch.nn.Identity()
    net.avgpool = torch.nn.Identity()
    return torch.nn.Sequential(net.conv1, net.bn1, net.relu, net.maxpool, net.layer1, net.layer2, net.layer3, net.layer4)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--blocks", type=int, required=True, help="basic blocks per stage: 1 (ResNet-10) or 2 (ResNet-18)")
    p.add_argument("--batch", type=int, required=True)
    p.add_argument("--size", type=int, default=128)
    p.add_argument("--threads", type=int, default=0, help="intra-op threads (0: PyTorch's default)")
    p.add_argument("--seconds", type=float, default=2.0)
    args = p.parse_args()
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    net = backbone([args.blocks] * 4)
    x = torch.randn(args.batch, 3, args.size, args.size)
    with torch.inference_mode():
        for _ in range(3):
            net(x)
        images, start = 0, time.perf_counter()
        while time.perf_counter() - start < args.seconds:
            net(x)
            images += args.batch
        elapsed = time.perf_counter() - start
    print(f"images_per_s {images / elapsed}")


if __name__ == "__main__":
    main()
