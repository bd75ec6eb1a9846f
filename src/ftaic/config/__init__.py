"""Scenario and campaign files: schema, error messages, TOML, cross-field checks, converters.

One module per job:

- :mod:`~ftaic.config.toml_io`: reading a TOML file (one-line errors) and writing one;
- :mod:`~ftaic.config.messages`: a pydantic error → one line naming file, key, value and fix,
  for any root model (the scenario's, the campaign's);
- :mod:`~ftaic.config.scenario_schema` and :mod:`~ftaic.config.scenario_checks`: the
  scenario's fields, and the checks that need more than one field;
  :mod:`~ftaic.config.scenario_load`: both together (``load_scenario``);
- :mod:`~ftaic.config.campaign_schema` and :mod:`~ftaic.config.campaign_checks`: the same for
  campaign files (loading, with the variants' merged scenarios, is :mod:`ftaic.campaign.spec`);
- :mod:`~ftaic.config.convert`: scenario values → what the simulation builds from them;
- :mod:`~ftaic.config.merge`: the deep merge of overrides into a table;
- :mod:`~ftaic.config.schema_docs`: the file formats from the fields' descriptions
  (``ftaic schema``, ``docs/scenario-format.md``).

The names users import stay where they were: :mod:`ftaic.scenario`, :mod:`ftaic.campaign.spec`.
Every name a file accepts for a sensor, fault kind, test or option is in :mod:`ftaic.vocabulary`.
"""
