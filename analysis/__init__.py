"""Analysis of SALAS experiments: tables, statistics and the paper's figures."""
