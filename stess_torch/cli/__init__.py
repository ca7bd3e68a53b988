"""Console entry points of stess_torch (installed as ``stess-*`` commands)."""
