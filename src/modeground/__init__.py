"""modeground: GLiDE grounding classifiers from demonstrations and counterfactual perturbations."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("modeground")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0.0.0+local"
