"""The tuning report of a run, and the views of evaluations in the report's look.

Modules, each importing only those before it (none imports this package's ``__init__``,
which imports nothing, so importing one module does not load the others)::

    format, figure_size, pdf_images -> plots -> pages -> result_view, render -> build

- :mod:`.format`: numbers for tables (``fmt``);
- :mod:`.figure_size`: a figure's pixel size before it is drawn;
- :mod:`.pdf_images`: the PNG figures into the PDF as they are, and the PDF laid out with
  placeholders before the figures exist;
- :mod:`.plots`: the figures' building blocks and the report's figures;
- :mod:`.pages`: self-contained HTML pages and their PDF (WeasyPrint);
- :mod:`.result_view`: one or more evaluations as figures and HTML (``plot_result``,
  ``result_html``, ``save_plot``; ``mcatune simulate --plot``, ``compare``, the API's
  ``Evaluation.plot()``);
- :mod:`.render`: the report's figures drawn on two cores (a forked helper), its HTML
  written and its PDF laid out beside them (a second helper);
- :mod:`.build`: a run's report, one self-contained HTML file (inline PNG) and a PDF
  (``build_report(run_dir, out_dir)``, ``make_report``, ``render_html``, ``write_report``).
  It opens with the verdict (:mod:`mcatune.runs.verdict`): one green/amber/red line per
  check a platform operator needs, before any headline number.
"""
