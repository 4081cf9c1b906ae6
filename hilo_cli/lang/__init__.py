"""The equation language: tokens and a parser to an AST (tokenizer, parser, nodes), the one table of callable
names (functions), name checks and the translation to CasADi (translate), errors located in the spec (located)."""
