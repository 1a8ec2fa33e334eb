"""Bundled benchmark suites (suites/*.toml), shipped as the package data of afc_mj.suites."""
