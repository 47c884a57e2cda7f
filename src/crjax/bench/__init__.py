"""`make bench`: each benchmark beside a reference measured in the same run (`walk`,
`render`, `train`, `eval`), their shared timing and table helpers (`util`), and the whole
table (`suite`, `python -m crjax.bench`)."""
