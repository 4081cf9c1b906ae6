"""Loading: a spec file to plain data with positions (yaml_reader, source_map), ``--set`` overrides
(overrides), and the data files it names (data_files)."""
