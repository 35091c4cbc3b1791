"""Expert demonstrations for continuous-control imitation, under one import path: the validated sets and transitions
in memory (:mod:`distirl.data.demo_set`), the documented ``.npz`` file format, its loading and writing
(:mod:`distirl.data.demo_files`), and recording from a policy checkpoint (:mod:`distirl.data.recording`). Readers of
the ``imitation`` library's files and of Minari datasets are :mod:`distirl.data.imitation_io` and
:mod:`distirl.data.minari_io`."""
from distirl.data.demo_files import (
    FIELDS,
    FORMAT_VERSION,
    MINARI_PREFIX,
    NOT_NPZ,
    check_out_path,
    load_demos,
    read_npz,
    save_demos,
)
from distirl.data.demo_set import (
    ACTION_TOLERANCE,
    MAX_ABS_OBS,
    NUMERIC_META,
    DemoError,
    DemoSet,
    Transitions,
    check_meta,
    from_trajectories,
)
from distirl.data.recording import normalized_score, random_return, record_demos, rollout_episodes, space_spec

__all__ = [
    "ACTION_TOLERANCE", "FIELDS", "FORMAT_VERSION", "MAX_ABS_OBS", "MINARI_PREFIX", "NOT_NPZ", "NUMERIC_META",
    "DemoError", "DemoSet", "Transitions", "check_meta", "check_out_path", "from_trajectories", "load_demos",
    "normalized_score", "random_return", "read_npz", "record_demos", "rollout_episodes", "save_demos", "space_spec",
]
