"""The bundled study files (afc-mj study NAME): shipped as package data."""
