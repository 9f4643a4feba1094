"""Learned networks of the CMA model (imported as ``hybrid_drive.models``).

The LSTM steering policy of sec. III-B (:mod:`.lstm_policy`, trained by :mod:`.train_policy`)
and the perception networks of sec. III-A: the row-anchor network (:mod:`.row_anchor_cnn`, the
default) and the paper's (:mod:`.perception_cnn`), trained by :mod:`.train_perception` and
:mod:`.perception_loop`, run in the loop by :mod:`.cnn_perception`; weights in ``weights/``.
The submodules import torch; this package itself does not, so ``hybrid_drive.registry``
can register ``lstm`` without loading it.
"""
