"""A campaign's data: its records, the MCAP recording, the run index, the comparison with the model and the report."""
