"""`python -m hasd_jax.labeling {serve,train,export,screenshot}`; errors: one `error:` line, exit 2."""
from __future__ import annotations

import argparse
import sys

from hasd_jax.labeling import LabelingError


def _hidden(s: str) -> tuple[int, ...]:
    try:
        h = tuple(int(v) for v in s.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError("hidden sizes: comma-separated integers, e.g. 256,256,256") from None
    if not h or min(h) < 1:
        raise argparse.ArgumentTypeError("hidden sizes must be positive")
    return h


class _Parser(argparse.ArgumentParser):
    """Usage mistakes are one `error:` line and exit 2, like every other error."""

    def error(self, message: str):
        print(f"error: {message}", file=sys.stderr)
        sys.exit(2)


def parser() -> argparse.ArgumentParser:
    p = _Parser(prog="python -m hasd_jax.labeling", description=__doc__)
    sub = p.add_subparsers(dest="cmd", required=True, parser_class=_Parser)

    s = sub.add_parser("serve", help="label segment pairs of a run in the browser")
    s.add_argument("--run", required=True, help="a run's directory, evaluated (its stored rollouts are cut into pairs)")
    s.add_argument("--dir", default=None, help="labeling folder (default <run>/labeling)")
    s.add_argument("--host", default="127.0.0.1", help="bind address (default localhost only)")
    s.add_argument("--port", type=int, default=8765, help="0 picks a free port")
    s.add_argument("--annotator", default="anonymous")
    s.add_argument("--segment", type=int, default=25, help="steps per segment (new query sets only)")
    s.add_argument("--queries", type=int, default=200, help="pairs in a new query set")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--selection", default="uniform", choices=("uniform", "disagreement"))
    s.add_argument("--model", default=None, help="reward model for --selection disagreement")
    s.add_argument("--verbose", action="store_true", help="log every request")

    t = sub.add_parser("train", help="train the reward ensemble from labels")
    t.add_argument("--labels", required=True, help="labels.sqlite, .jsonl or .csv")
    t.add_argument("--queries", default=None, help="queries.npz (default: next to the labels)")
    t.add_argument("--out", required=True, help="reward model file (.npz)")
    # the fit's settings: those given replace TrainSettings' defaults (FeedbackConfig's fields)
    t.add_argument("--epochs", type=int, help="feedback.max_epochs (the paper used 10000)")
    t.add_argument("--stop-accuracy", type=float,
                   help="end the fit once its train accuracy exceeds this (default 1: every epoch runs)")
    t.add_argument("--ensemble", type=int)
    t.add_argument("--hidden", type=_hidden)
    t.add_argument("--lr", type=float)
    t.add_argument("--batch-size", type=int)
    t.add_argument("--holdout", type=float, help="share of the labels held out")
    t.add_argument("--seed", type=int)

    e = sub.add_parser("export", help="write a run's labels as .jsonl (self-contained) or .csv")
    e.add_argument("--run", required=True)
    e.add_argument("--dir", default=None, help="labeling folder (default <run>/labeling)")
    e.add_argument("--out", required=True)

    c = sub.add_parser("screenshot", help="a PNG of the page (headless Chromium via Playwright)")
    c.add_argument("--run", required=True)
    c.add_argument("--dir", default=None)
    c.add_argument("--out", default="docs/labeling.png")
    c.add_argument("--chromium", default="/usr/bin/chromium")
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        return {"serve": _serve, "train": _train, "export": _export, "screenshot": _screenshot}[args.cmd](args)
    except (LabelingError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


def _serve(a) -> int:
    from hasd_jax.labeling.server import make_app, make_server

    app = make_app(a.run, a.dir, a.annotator, a.queries, a.segment, a.seed, a.selection, a.model)
    meta = app.queries.meta
    if (meta.get("segment"), meta.get("queries")) != (a.segment, a.queries):
        print(f"note: resuming the existing query set ({app.queries.size} pairs of {meta.get('segment')} steps);"
              f" use --dir for a new one", file=sys.stderr)
    srv = make_server(app, a.host, a.port, a.verbose)
    print(f"labeling {a.run}: {srv.url}  ({app.queries.size} pairs, {app.store.count()} labels so far, "
          f"stored in {app.store.path}); Ctrl-C to stop", flush=True)
    try:
        srv.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        srv.server_close()
        app.store.close()
    return 0


def _train(a) -> int:
    from hasd_jax.labeling.reward_model import TrainSettings, train_and_save

    given = {"max_epochs": a.epochs, "stop_accuracy": a.stop_accuracy, "ensemble": a.ensemble, "hidden": a.hidden,
             "lr": a.lr, "batch_size": a.batch_size, "holdout": a.holdout, "seed": a.seed}
    s = TrainSettings(**{k: v for k, v in given.items() if v is not None})
    def progress(epoch: int, loss: float) -> None:
        print(f"epoch {epoch}/{s.max_epochs}  loss {loss:.4f}", file=sys.stderr, flush=True)

    r = train_and_save(a.labels, a.out, s, a.queries, progress if s.max_epochs > 500 else None)
    print(f"reward model: {s.ensemble} members {'x'.join(map(str, s.hidden))}, {r['epochs']} epochs on "
          f"{r['n_train']} labels ({r['n_skipped']} skips dropped); train accuracy {r['train_accuracy']:.3f}, "
          f"held-out accuracy {r['heldout_accuracy']:.3f} on {r['n_heldout']}; saved {a.out}")
    print(f"use it with TEACHER=learned:{a.out}")
    return 0


def _export(a) -> int:
    from hasd_jax.labeling.export import export_labels

    from hasd_jax.rundir import RunPaths

    n = export_labels(a.dir or RunPaths(a.run).labeling, a.out)
    print(f"exported {n} labels to {a.out}")
    return 0


def _screenshot(a) -> int:
    from hasd_jax.labeling.screenshot import screenshot

    screenshot(a.run, a.out, label_dir=a.dir, chromium=a.chromium)
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
