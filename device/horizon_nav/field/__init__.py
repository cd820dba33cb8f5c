"""Earth field tests: capture bundles' fixes against the GNSS truth recorded with them
(``horizon-nav field-report``). `truth` picks the truth from gnss.json, `errors` the ENU error
and the statistics, `terrain` the range to the horizon and the relief from a DEM, `analyse`
walks the bundles into the report JSON, `report` draws the figures and report.md."""
