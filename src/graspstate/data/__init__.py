"""Data layer: the GSA on-disk layout, multirate windows, splits, normalisation, cache, datasets."""
