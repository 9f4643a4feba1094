"""Data sets with the content of the paper's RVD (sec. IV-B): generation, format, reading.

``torch`` loads only with :func:`hybrid_drive.dataset.torch_dataset.RoadVehicleDataset`.
"""

from .format import (ACTION_COLUMNS, FORMAT_NAME, FORMAT_VERSION, IMAGE_COLUMNS, LABEL_COLUMNS,
                     MAP_COLUMNS, MASK_COLUMNS, STATE_COLUMNS, DatasetError, Recording,
                     open_dataset)
from .generate import GenerateSettings, generate_dataset

__all__ = ["ACTION_COLUMNS", "FORMAT_NAME", "FORMAT_VERSION", "IMAGE_COLUMNS", "LABEL_COLUMNS",
           "MAP_COLUMNS", "MASK_COLUMNS", "STATE_COLUMNS", "DatasetError", "GenerateSettings",
           "Recording", "generate_dataset", "open_dataset"]
