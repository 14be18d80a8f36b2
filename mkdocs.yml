site_name: nmes
site_description: Closed-loop neuromuscular electrical stimulation in Python
docs_dir: docs
strict: true
repo_name: nmes
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
  palette:
    primary: teal
nav:
  - Home: index.md
  - Safety (read first): safety.md
  - Getting started: getting-started.md
  - Guides:
      - Experiments and studies: experiments.md
      - Parameters: parameters.md
      - Virtual subjects: population.md
      - Personalised subjects (identification): identification.md
      - Large cohorts: scale.md
      - Hardware: hardware.md
      - Exports and imports: interop.md
      - Gymnasium environment: gym.md
      - Extending: extending.md
  - API reference:
      - Plants: api/plants.md
      - Controllers: api/controllers.md
      - Simulate: api/simulate.md
      - Cohorts: api/cohorts.md
      - Hardware: api/hardware.md
      - Interop, provenance, Gymnasium: api/interop.md
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: null
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 2
            members_order: source
            filters: ["!^_"]
            show_signature_annotations: true
            separate_signature: true
