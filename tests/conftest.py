"""Puts this folder on the import path, so that tests in any subfolder share its helper modules
(gear_variants), whichever test file runs alone."""
