"""The report: ``tables`` (every table, from the run's numbers), ``figures`` (the paper's Fig. 2
and 3 and a comparison), ``render`` (Markdown and self-contained HTML), ``write`` (the report
folder, written atomically: :func:`make_report`)."""
