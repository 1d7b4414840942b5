"""Ground motions: records, processing, response spectra, GB 50011 artificial waves."""
