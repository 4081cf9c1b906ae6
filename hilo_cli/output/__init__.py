"""Writers: a closed loop's results folder (results, plots), the JSON Schema (schema) and the spec
reference (spec_docs)."""
