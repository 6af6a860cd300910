"""Bundled data: demo photo, objects, graphs, models."""
from pathlib import Path

RESOURCES_DIR = Path(__file__).resolve().parent
