"""System identification: sine sweeps, H1 frequency responses, transfer-function fits, specimen peaks."""

from rtdsst.identify.fit import FittedTransferFunction, ModelComparison, compare_models, fit_transfer_function
from rtdsst.identify.frf import FrequencyResponse, h1_estimate
from rtdsst.identify.specimen import SpecimenFrequencies, natural_frequencies
from rtdsst.identify.sweep import SineSweep, sine_sweep
from rtdsst.identify.table_id import drive_table, identify_table

__all__ = [
    "FittedTransferFunction",
    "FrequencyResponse",
    "ModelComparison",
    "SineSweep",
    "SpecimenFrequencies",
    "compare_models",
    "drive_table",
    "fit_transfer_function",
    "h1_estimate",
    "identify_table",
    "natural_frequencies",
    "sine_sweep",
]
