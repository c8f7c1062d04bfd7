"""What accuracy costs: the report, the area-light study, the preview and the table reader they share."""
