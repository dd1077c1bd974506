"""glmono: georeference oblique photographs against a DEM."""
