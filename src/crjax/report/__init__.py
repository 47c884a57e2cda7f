"""Reporting: the reduced-scale paper suite and its tables (`paper` with `paper_budget`,
`paper_breakdown`, `paper_domain`, `paper_figures`), the paper's figures (`figures`),
dataset and walk plots (`plots`) and dataset statistics (`stats`, `crjax stats`)."""
