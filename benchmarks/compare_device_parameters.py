"""Device-style parameters of simulated taps, to compare two versions of the package.

Usage (the same seeds; run it once per version and compare the JSON files)::

    PYTHONPATH=<old tree> python benchmarks/compare_device_parameters.py old.json
    PYTHONPATH=<new tree> python benchmarks/compare_device_parameters.py new.json

300 taps with beta 0.3-1.8, f 8-45 Hz, SNR 5-40 dB; per tap F_hz, D, R_ms, C and the
onset index (or the error's name).
"""

import json
import sys
import warnings

import numpy as np

from bayesmuscle.device import device_parameters
from bayesmuscle.model import ModeParameters
from bayesmuscle.recording import detect_onset
from bayesmuscle.simulate import simulate_tap

warnings.simplefilter("ignore")
gen = np.random.default_rng(7)
out = []
for i in range(300):
    b, f, snr = gen.uniform(0.3, 1.8), gen.uniform(8, 45), gen.uniform(5, 40)
    rec = simulate_tap(ModeParameters.from_decrement(b, f), snr_db=snr, rng=i)
    try:
        d = device_parameters(rec)
        out.append([d.F_hz, d.D, d.R_ms, d.C, detect_onset(rec.acceleration_m_s2)])
    except Exception as exc:  # a tap without a measurable oscillation
        out.append(type(exc).__name__)
with open(sys.argv[1], "w") as fh:
    json.dump(out, fh)
print(f"{len(out)} taps written to {sys.argv[1]}")
