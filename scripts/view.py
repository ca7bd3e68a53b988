"""See a run in the browser: ``python scripts/view.py RUN_DIR [--trial K] [--port P]``.

A thin wrapper of :mod:`stess_torch.cli.view` (installed as ``stess-view``).
"""

from stess_torch.cli.view import main

if __name__ == "__main__":
    main()
