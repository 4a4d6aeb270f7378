"""Global sensitivity from sweep results: standardized regression coefficients.

A linear model is fitted to the standardized data (each column minus its
mean, divided by its standard deviation)::

    (y - mean(y)) / std(y) = sum_i SRC_i * (x_i - mean(x_i)) / std(x_i) + e

``SRC_i`` is the change of the output, in standard deviations, for a change
of one standard deviation of input ``i`` with the others held fixed.  For
independent inputs (a grid, or independent random draws) sum(SRC_i^2) ~ R^2
and ``SRC_i^2`` is the share of the output variance input ``i`` explains.

The coefficients mean something only when the linear model fits: look at
R^2 (returned with them).  Above about 0.7 they rank the inputs well; below
that the output depends non-linearly on the inputs or on their interactions.
``ranks=True`` fits on the ranks instead (SRRC), which holds for any
monotone dependence.  Reference: A. Saltelli et al., *Global Sensitivity
Analysis: The Primer*, Wiley 2008, section 1.2.5.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

__all__ = ["R2", "rank_sensitivity", "standardized_regression"]

R2 = "r2"
"""Index label of the coefficient of determination in the results."""


def _numeric(df: pd.DataFrame, columns: Sequence[str]) -> pd.DataFrame:
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise ValueError(f"columns {missing} are not in the table; it has {list(df.columns)}")
    out = {}
    for c in columns:
        try:
            out[c] = pd.to_numeric(df[c], errors="raise").astype(float)
        except (TypeError, ValueError):
            raise ValueError(f"column {c!r} is not numeric; sensitivity needs numeric inputs and outputs") from None
    return pd.DataFrame(out, index=df.index)


def _ok(df: pd.DataFrame) -> pd.DataFrame:
    return df[df["status"] == "ok"] if "status" in df.columns else df


def standardized_regression(df: pd.DataFrame, inputs: Sequence[str], output: str, *,
                            ranks: bool = False) -> pd.Series:
    """Standardized regression coefficients of ``output`` on ``inputs``.

    Parameters
    ----------
    df : pandas.DataFrame
        Sweep results; rows with ``status != "ok"`` and rows with a missing
        input or output are dropped.
    inputs : sequence of str
        Numeric input columns (the varied keys).
    output : str
        Numeric output column (a metric).
    ranks : bool
        Regress the ranks (SRRC) instead of the values.

    Returns
    -------
    pandas.Series
        ``SRC_i`` for each input (NaN for an input that does not vary), then
        ``r2``, the coefficient of determination of the fit (NaN when the
        output does not vary).  Named ``output``.

    Raises
    ------
    ValueError
        Missing or non-numeric column, or fewer rows than inputs + 2.
    """
    inputs = list(inputs)
    data = _numeric(_ok(df), inputs + [output]).dropna()
    if ranks:
        data = data.rank()
    result = pd.Series(np.nan, index=inputs + [R2], name=output, dtype=float)
    std = data.std(ddof=1)
    varying = [c for c in inputs if std[c] > 0]
    if len(data) < len(varying) + 2:
        raise ValueError(f"{output}: {len(data)} usable rows for {len(varying)} varying inputs; "
                         "need at least inputs + 2")
    if not varying or not std[output] > 0:
        return result
    z = (data - data.mean()) / std
    x = z[varying].to_numpy()
    y = z[output].to_numpy()
    coef, *_ = np.linalg.lstsq(x, y, rcond=None)
    residual = y - x @ coef
    result[varying] = coef
    result[R2] = 1.0 - float(residual @ residual) / float(y @ y)
    return result


def rank_sensitivity(df: pd.DataFrame, inputs: Sequence[str], outputs: Sequence[str], *,
                     ranks: bool = False) -> pd.DataFrame:
    """SRC of every output on every input, most influential input first.

    Returns
    -------
    pandas.DataFrame
        Rows: the inputs, sorted by decreasing mean |SRC| over the outputs,
        then a last row ``r2``; columns: the outputs.
    """
    table = pd.concat([standardized_regression(df, inputs, out, ranks=ranks) for out in outputs], axis=1)
    order = table.drop(index=R2).abs().mean(axis=1).sort_values(ascending=False, kind="stable").index
    table = table.loc[[*order, R2]]
    table.index.name = "input"
    return table
