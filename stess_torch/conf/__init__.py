"""The Hydra configs (config.yaml and its groups), shipped inside the package."""
