"""Real human feedback: a local labeling web app, an offline reward model, a learned teacher.

    python -m hasd_jax.labeling serve --run RUN_DIR     label segment pairs in the browser
    python -m hasd_jax.labeling export --run RUN_DIR --out labels.jsonl
    python -m hasd_jax.labeling train --labels PATH --out reward.npz
    TEACHER=learned:reward.npz make train ...            use it as the simulated teacher

Everything a run's labeling session writes lives in <run>/labeling/: queries.npz (the fixed query
set), labels.sqlite (one row per answer) and img/ (the rendered segment images).
"""


class LabelingError(ValueError):
    """A user-facing error: the CLI prints it as one `error: ...` line and exits 2."""
