# The documentation site: `make docs` builds it into site/ with --strict (CI does the same), so
# a broken link, anchor or API reference fails the build. The pages stay plain Markdown that
# reads the same on GitHub; docs/index.md says how links to files outside docs/ are written.
site_name: ftaic
site_description: Fault-tolerant control of robot manipulators with sensory faults using unbiased active inference
docs_dir: docs
site_dir: site
# docs/ also holds the scripts that regenerate its figures and tables; they are not pages
exclude_docs: |
  *.py

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

nav:
  - Home: index.md
  - User guide:
      - Scenario and campaign file formats: scenario-format.md
      - Monte Carlo campaigns: campaigns.md
      - Campaigns on a Dask cluster: cluster.md
      - The 7-DOF Panda: panda.md
      - Your own arm (URDF): urdf.md
      - Fault detection, isolation and recovery: fdi.md
      - Examples: examples.md
  - Explanation:
      - Conventions: conventions.md
      - Notation: notation.md
      - Architecture: architecture.md
      - Decisions: decisions.md
  - Results:
      - Validation: validation.md
      - Performance: performance.md
      - Reliability: reliability.md
      - Disturbance or sensor fault?: disturbance_study.md
  - API reference:
      - Overview: api/index.md
      - ftaic: api/ftaic.md
      - ftaic.scenario: api/scenario.md
      - ftaic.simulation: api/simulation.md
      - ftaic.control: api/control.md
      - ftaic.calibration: api/calibration.md
      - ftaic.inference: api/inference.md
      - ftaic.diagnosis: api/diagnosis.md
      - ftaic.robots: api/robots.md
      - ftaic.sensors: api/sensors.md
      - ftaic.sim: api/sim.md
      - ftaic.gp: api/gp.md
      - ftaic.campaign: api/campaign.md
      - ftaic.baselines: api/baselines.md
      - ftaic.metrics: api/metrics.md
      - ftaic.errors: api/errors.md

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - footnotes
  - def_list
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.highlight:
      anchor_linenums: true
  - pymdownx.inlinehilite
  - toc:
      permalink: true
      # GitHub's slugs (Unicode kept, hyphens not merged), so that the pages' `page.md#heading`
      # links resolve on GitHub and here alike
      slugify: !!python/object/apply:pymdownx.slugs.slugify
        kwds:
          case: lower

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          # static analysis (griffe): nothing is imported, so numba compiles nothing
          paths: [src]
          options:
            # src/ftaic/diagnosis/ has no __init__.py; griffe alone would skip it
            extensions:
              - docs/griffe_namespace_packages.py:NamespaceSubpackages
              - docs/griffe_namespace_packages.py:RestRoles
            # the docstrings are free-form prose (with reST roles), not Google/NumPy/Sphinx
            # sections: parse none, render them as they are
            docstring_style: null
            show_source: false
            members_order: source
            filters: ["!^_"]
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            show_symbol_type_toc: true
            show_signature_annotations: true
            separate_signature: true
            show_if_no_docstring: false
            heading_level: 2
