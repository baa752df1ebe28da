"""Profiling: measured per-stage timing of the pipeline and a simulated Snapdragon 820A timing.

* :mod:`~linemark.profile.measure`: ``StageTimer`` (per-frame stage timings), stage statistics, peak memory;
* :mod:`~linemark.profile.opcount`: per-node MACs and bytes of an ONNX graph from its inferred shapes;
* :mod:`~linemark.profile.platforms`: the one documented table of platform constants;
* :mod:`~linemark.profile.roofline`: per-node roofline time on one compute unit;
* :mod:`~linemark.profile.simulate`: the whole-pipeline model (stitching traffic, CPU stages scaled);
* :mod:`~linemark.profile.report`: text tables and the JSON the studio's profiler panel reads.

Everything simulated is a model, not a measurement, and is labelled so (:data:`SIM_LABEL`).
"""

SIM_LABEL = "SIMULATED — a roofline model, not a measurement"
