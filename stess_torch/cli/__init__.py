"""Command-line entry points (stess-train) installed with the package."""
