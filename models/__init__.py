"""Learned networks of the CMA model (imported as ``hybrid_drive.models``).

The LSTM steering policy of sec. III-B (:mod:`.lstm_policy`, trained by :mod:`.train_policy`,
weights in ``weights/``); the perception CNN of sec. III-A is to come. The submodules import
torch; this package itself does not, so ``hybrid_drive.controllers`` can register ``lstm``
without loading it.
"""
