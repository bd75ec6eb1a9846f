"""The paper's Section V reproduced: experiments, Table I, figures and the report."""
