"""Bundled MJCF plant models (installed as the package ``afc_mj.models``)."""
