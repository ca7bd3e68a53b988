"""The Hydra configs (config.yaml and its groups): the package reads them as ``stess_torch.conf``
(setup.py maps this folder into the package, so a wheel carries them)."""
