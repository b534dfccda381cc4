"""The Hydra schemas read these YAML files (`pkg://jaxcur.configs`); they ship with the package."""
