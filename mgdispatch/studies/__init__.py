"""The studies: the paper's case studies (``paper_cases``) and their measures (``metrics``), the
published numbers (``paper``), the calibration against them (``calibrate``), the kappa sweep
(``kappa_sweep``), and the run contract of ``mgdispatch run`` (``run``)."""
