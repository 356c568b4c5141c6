"""Vision-language constraint detectors."""
