"""What the perception networks' tests share."""

import torch


def randomise_batch_norm(net: torch.nn.Module) -> torch.nn.Module:
    """``net`` in eval mode with random batch-norm statistics and affine parameters, so that
    folding them into the convolutions is tested on more than the identity."""
    for m in net.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.uniform_(-0.2, 0.2)
            m.running_var.uniform_(0.5, 2.0)
            m.weight.data.uniform_(0.5, 1.5)
            m.bias.data.uniform_(-0.1, 0.1)
    return net.eval()
