"""What is run on a case: one subpackage per study (``paper``: the paper's Cases 0, 1, 2, their
calibration and the kappa sweep; ``security``; ``sweep``; ``mpc``) and what they share: the measures
of a simulated case (``metrics``), a case's typed summary (``case_summary``), the run contract of
``mgdispatch run`` (``run``) and the check of each kind of workbook (``workbook_kinds``)."""
