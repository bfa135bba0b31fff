"""The built-in bus between processes of one host (python-can interface ``localcan``)."""
