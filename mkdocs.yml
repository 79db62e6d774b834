site_name: social-party
site_description: "MGpi (AAMAS 2020): a PettingZoo simulator of multi-group conversation, its scripted expert, and an imitation learner."
docs_dir: docs
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy

nav:
  - Home: index.md
  - The environment: env.md
  - Fidelity to the paper: fidelity.md
  - Layouts: layouts.md
  - The learner: learner.md
  - Closed loop and DAgger: closed_loop.md
  - Group identification: groups.md
  - Integrations: integrations.md
  - Performance: performance.md
  - Scaling out: scale.md
  - Testing: testing.md
  - Results: results.md
  - Architecture: architecture.md
  - API reference: api.md

exclude_docs: |
  make_figures.py

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.arithmatex:
      generic: true

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          options:
            show_source: false
            show_root_heading: true
            docstring_style: google
            members_order: source
            heading_level: 2

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
