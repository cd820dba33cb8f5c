"""The instrument: the handheld's hardware as data and arithmetic (issue 9).

``tradestudy`` (the paper's Tables 3-7 as CSV data), ``optics`` (FOV, IFOV, pixel footprint,
limiting star magnitude), ``budget`` (pointing, pixel noise and DEM resolution to the expected
position error), ``bom`` (the bill of materials and its total). Pure numpy, no hardware imports;
the data live in the repository's ``hw/`` directory (`paths.hw_dir`).
"""
