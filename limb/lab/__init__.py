"""The motion lab: C3D trials into OpenSim's terms (axes, foot loads, EMG envelopes, a report)
and marker-set templates for any marker set.

- :mod:`limb.lab.axes`: lab axes -> OpenSim axes, stated or found from the data;
- :mod:`limb.lab.plates`: force plates -> the ground reaction on each foot;
- :mod:`limb.lab.emg`: raw EMG channels -> normalised envelopes per muscle;
- :mod:`limb.lab.names`: the name -> body map, name patterns for feet and pelvis;
- :mod:`limb.lab.trial`: :func:`~limb.lab.trial.import_c3d` and the files it writes;
- :mod:`limb.lab.template`: a marker set from a static trial and a name -> body map;
- :mod:`limb.lab.report`: the one-page PNG report.

The ground floor: nothing here imports ``online`` or ``offline_tables``.
"""

from __future__ import annotations

from limb.lab.axes import LabAxes, detect_lab_axes, parse_lab_axes
from limb.lab.names import BodyMap, read_body_map
from limb.lab.trial import LabTrial, import_c3d

__all__ = ["BodyMap", "LabAxes", "LabTrial", "detect_lab_axes", "import_c3d", "parse_lab_axes",
           "read_body_map"]
