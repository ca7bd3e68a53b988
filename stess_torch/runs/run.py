"""Run a configured experiment: a progress bar, TensorBoard per trial, trials in one process or split."""

from __future__ import annotations

from pathlib import Path

from ..errors import ConfigError, config_context
from .checks import check_counts
from .kinds import runner_class
from .outputs import tensorboard_writers
from .parallel import read_manifest, resolve_workers, run_sharded
from .report import write_report

__all__ = ["run_experiment", "tensorboard_writers"]


def run_experiment(cfg, out_dir: Path, resume: bool = False, workers: int | None = None) -> dict:
    """Run ``cfg``'s experiment into ``out_dir`` with a progress bar and TensorBoard per trial.

    Writes the whole run directory (docs/protocol.md): what ``TrialRunner.run`` writes, also
    for a run split over processes or a runner with its own ``run``, and config.yaml, returns.png.

    ``resume``: continue the run whose checkpoint is in ``out_dir`` (``cfg`` must
    be its config), in as many processes as it started with.
    ``workers``: processes to split the trials over (``parallel.py``); by
    default the config's ``workers`` (auto: one per core).
    """
    from tqdm import tqdm

    out_dir = Path(out_dir)
    check_counts(cfg)   # before the bar and the workers read them
    if resume:
        n, sharded = None, read_manifest(out_dir) is not None   # the layout it started with
    else:
        n = resolve_workers(cfg, workers)
        if cfg.get("view") and n > 1:   # the live view observes one runner: all trials in this process
            if str(cfg.get("workers")) != "auto" or workers is not None:
                raise ConfigError(f"view=true shows the trials of one process; got workers={n} (use workers=1)")
            n = 1
        sharded = n > 1
    bar = tqdm(total=int(cfg.trials) * int(cfg.exp.rollouts), desc=cfg.exp.name, unit="roll-out",
               disable=not cfg.progress)
    with bar:
        if sharded:
            if cfg.get("view"):
                raise ConfigError("view=true: this run was started in several processes; resume it with view=false")
            summary = run_sharded(cfg, out_dir, n, resume=resume, progress=bar)
            write_report(cfg, out_dir)
            return summary
        cls = runner_class(cfg)
        with config_context(f"setting up exp={cfg.exp.name!r}"):   # a subclass's own checks of its config
            runner = cls(cfg, out_dir, writer_factory=tensorboard_writers(out_dir))
        live = None
        try:
            if cfg.get("view"):
                from ..viewer import LiveView  # viser only when asked for (the viewer extra)
                from .runner import TrialRunner

                if not isinstance(runner, TrialRunner):   # the view reads a TrialRunner's robot, setup and trials
                    raise ConfigError(f"view=true shows the trials of a TrialRunner; exp.kind "
                                      f"{cfg.exp.get('kind')!r} runs a {type(runner).__name__}")
                live = LiveView(runner, port=int(cfg.get("view_port", 8080)))
                runner.observers.append(live)
            summary = runner.run(progress=bar, resume=resume)
            if not runner.reported:   # a runner with its own run() (the global one)
                write_report(cfg, out_dir)
            if live is not None:
                live.finish(summary)
                if cfg.get("view_keep", True):   # the page keeps the final state until Ctrl-C
                    from ..viewer import wait_forever

                    bar.close()
                    print(f"training finished; the viewer stays up at port {live.server.get_port()} "
                          "(Ctrl-C to stop, or view_keep=false)", flush=True)
                    wait_forever()
            return summary
        finally:
            if live is not None:
                live.close()
            runner.close()
