"""The scriptable API, ``import mcatune as mt`` (docs/api.md): one module per noun, each
importing what it needs, so that a command loads only its own stage.

- :mod:`~mcatune.api.evaluation`: ``evaluate``, ``simulator``, ``Evaluation``;
- :mod:`~mcatune.api.simulation`: ``simulate`` (a set on every trace of a config or run);
- :mod:`~mcatune.api.traces`: ``as_trace``, ``trace`` (read, summarise, convert);
- :mod:`~mcatune.api.building`: ``build``, ``build_fmus``, ``fmu_dir``;
- :mod:`~mcatune.api.inspection`: ``inspect``, ``mapping_template``;
- :mod:`~mcatune.api.frequency`: ``bode``;
- :mod:`~mcatune.api.runs`: ``load_config``, ``tune``, ``open_run``, ``continue_run``,
  ``verdict``, ``write_report``;
- :mod:`~mcatune.api.delivery`: ``export``, ``compare``, ``sensitivity``.

``mcatune/__init__.py`` lists every name (``mt.<name>``, imported on first use); this
package imports none of its modules itself.
"""
