"""Fuzz targets shared by the bounded Hypothesis tests and the atheris runs (``make fuzz``)."""
