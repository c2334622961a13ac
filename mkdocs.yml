# The documentation site: `pip install -e ".[docs]" && mkdocs serve`; CI runs `mkdocs build --strict`,
# so a broken link, a page missing from the nav or an unresolved API reference fails the build.
site_name: otter_gym
site_description: A fault-tolerant pitch-tracking benchmark on the Twin Otter
docs_dir: docs
# the build's helpers live beside the pages but are not pages themselves
exclude_docs: |
  /_build/

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - navigation.indexes
    - search.highlight
    - search.suggest
    - content.code.copy
    - toc.follow
  palette:
    # light and dark, following the reader's system setting until toggled
    - media: "(prefers-color-scheme: light)"
      scheme: default
      toggle:
        icon: material/weather-night
        name: Dark mode
    - media: "(prefers-color-scheme: dark)"
      scheme: slate
      toggle:
        icon: material/weather-sunny
        name: Light mode

# every check at warning level, which --strict turns into a failure: by default a link to a missing
# anchor, or one MkDocs cannot read, is only logged
validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

hooks:
  - docs/_build/hooks.py

markdown_extensions:
  - tables
  - admonition
  - attr_list
  - md_in_html
  - footnotes
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.highlight:
      anchor_linenums: true
  - pymdownx.inlinehilite

plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            # Both styles are in the code: numpydoc (dynamics, scoring, wrappers...) and Google
            # (evaluation, validation, baselines.registry). A per-page `docstring_style` does not
            # work: the whole package is loaded, and its docstrings parsed, with the options of the
            # first page that needs it. So the style is detected per docstring: a numpydoc
            # underline first, then a Google `Args:`-style header, numpydoc when neither.
            docstring_style: auto
            docstring_options:
              default: numpy
              style_order: [numpy, google]
              per_style_options:
                # a Returns entry without a type, for a function with no return annotation, is no
                # defect worth failing the strict build for
                numpy: {warn_missing_types: false}
                google: {warn_missing_types: false}
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            show_symbol_type_heading: true
            show_symbol_type_toc: true
            members_order: source
            filters: ["!^_"]
            separate_signature: true
            show_signature_annotations: true
            signature_crossrefs: true
            merge_init_into_class: true
            heading_level: 2
            extensions:
              # Sphinx roles and doctests in the docstrings, shown as Markdown (docs/_build/docstrings.py says how)
              - docs/_build/docstrings.py

nav:
  - Home: index.md
  - Using it:
      - environment.md
      - policies.md
      - own-policy.md
      - commands.md
      - seeds.md
  - Results:
      - results.md
      - performance.md
      - paper.md
  - Design:
      # the pages' own titles are sentences; the nav needs names
      - The plant: MODEL.md
      - The controllers: CONTROLLER.md
      - Scoring: SCORING.md
      - Public interface: API.md
      - Physics and code layout: design.md
  - Reference:
      - reference/index.md
      - reference/env.md
      - reference/scenarios.md
      - reference/levels.md
      - reference/faults.md
      - reference/performance.md
      - reference/scoring.md
      - reference/evaluation.md
      - reference/wrappers.md
      - reference/policies.md
      - reference/dynamics.md
      - reference/baselines.md
