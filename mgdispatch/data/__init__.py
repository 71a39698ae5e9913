"""The workbook and its schema: ``schema`` (the data dictionary), ``xlsx`` (raw cells in and out),
``parse`` (typed values), ``validate`` (the checks and :func:`read_case`, the one way in),
``case`` (the validated Case), ``profiles`` (time grids and loads on them), ``records``
(plain records and back)."""
