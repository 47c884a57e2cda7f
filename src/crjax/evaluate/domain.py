"""Evaluating a run on a dataset it was not trained on (cross-domain: other homes, imported
scenes): `crjax eval --workdir RUN --data OTHER [--calibration-data OWN]`.

What may differ is the scenes. What may not is what the labels and the ground truth mean:
the agent (its radius and step length: the distance function is the clearance for that
radius, in steps of that length), the turns of egocentric data (its labels are per
action), and, where OTHER stores rendered frames, the camera. `evaluate.run` refuses
those with the message `incompatibility` gives, naming the field.

The decoding choices (epsilon, thresholds) and the chance constant are made on the val
and train splits of OWN, the dataset the run was trained on (checked by its
fingerprint; by default the directory it was trained from, `train.loop.trained_on`), so
the other domain's labels are never seen, and the result is written beside the run's
own as <split>_metrics@<OTHER's directory name>_choices@<OWN's name>.json, so it never
replaces the in-domain result (`choice_data`). With OWN = OTHER the choices are made on
OTHER's own splits and the result is the run's <split>_metrics.json (the paper suite
scores its noise-free runs that way on the noisy test frames).
"""
from __future__ import annotations

from pathlib import Path

AGENT_FIELDS = ("radius", "forward_m")  # what the labels and the ground truth are in
EGO_FIELDS = ("turn_deg",)  # egocentric labels are per action
CAMERA_FIELDS = ("width", "height", "hfov_deg", "height_m", "pitch_deg")


def foreign(manifest: dict, record: dict) -> bool:
    """Whether the dataset of `manifest` is not the one the run (`record`) was trained on."""
    return manifest.get("fingerprint") != record.get("dataset_fingerprint")


def tag(data_dir) -> str:
    """The name a foreign dataset's results are filed under: its directory's name."""
    return Path(data_dir).resolve().name


def suffix(data_dir, calibration_data) -> str:
    """What a cross-domain result's file name carries: @<its dataset's name>_choices@<the
    run's own dataset's name>."""
    return f"@{tag(data_dir)}_choices@{tag(calibration_data)}"


def choice_data(workdir, data_dir, calibration_data, manifest: dict, record: dict,
                known_own=None):
    """(the dataset the choices are made on, its manifest or None when it is `data_dir`
    itself, the result file's suffix) for evaluating the run in `workdir` (its `record`)
    on `data_dir` (its `manifest`). calibration_data: as given (None: the run's own
    dataset when `data_dir` is foreign, found at `known_own`); a str for the errors."""
    from crjax.datasets.dataset import load_manifest

    if calibration_data is not None and same_dir(calibration_data, data_dir):
        return data_dir, None, ""
    if not foreign(manifest, record):
        if calibration_data is not None and foreign(load_manifest(calibration_data), record):
            raise ValueError(f"{calibration_data} is not the dataset {workdir} was trained "
                             "on (its fingerprint differs); pass the run's own training data")
        return data_dir, None, ""
    if calibration_data is None:
        if known_own is None or not Path(known_own).is_dir() or foreign(
                load_manifest(known_own), record):
            raise ValueError(
                f"{data_dir} is not the dataset {workdir} was trained on, and that dataset "
                f"is not where the run found it ({known_own or 'not recorded'}): pass "
                "--calibration-data with the run's training dataset (the choices and the "
                f"chance constant are made there), or --calibration-data {data_dir} to make "
                "them on this dataset's own val and train splits")
        calibration_data = known_own
    own = load_manifest(calibration_data)
    if foreign(own, record):
        raise ValueError(f"{calibration_data} is not the dataset {workdir} was trained on "
                         "(its fingerprint differs); pass the run's own training data")
    return calibration_data, own, suffix(data_dir, calibration_data)


def same_dir(a, b) -> bool:
    return Path(a).resolve() == Path(b).resolve()


def incompatibility(other: dict, own: dict | None, config) -> str | None:
    """Why `config`'s run cannot be evaluated on the dataset of manifest `other`, or None:
    a field the labels depend on that differs from `own` (the manifest of the run's
    training dataset; None: only what the run's config fixes is compared)."""
    oc = other.get("config") or {}
    ref = (own or {}).get("config") or {}
    fields = AGENT_FIELDS + (EGO_FIELDS if config.task == "egocentric" else ())
    for field in fields if own is not None else ():
        a, b = (oc.get("agent") or {}).get(field), (ref.get("agent") or {}).get(field)
        if a != b:
            return (f"the dataset's agent {field} is {a}, the run's training data's {b}: "
                    "its labels and ground truth mean something else")
    if other.get("images"):
        cam = oc.get("camera") or {}
        for field in CAMERA_FIELDS:
            want = getattr(config.camera, field)
            if cam.get(field) != want:
                return (f"the dataset's stored frames were rendered with camera {field} = "
                        f"{cam.get(field)}, the run's camera has {want}")
    return None
