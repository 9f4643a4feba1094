"""Learned networks of the CMA model (imported as ``hybrid_drive.models``).

The perception CNN (paper sec. III-A) and the LSTM steering policy (sec. III-B) live here; they
import torch, so ``import hybrid_drive`` does not import this package.
"""
