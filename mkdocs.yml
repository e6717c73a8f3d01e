site_name: sb3-rank2reward
site_description: Rank2Reward shaped rewards learned from passive video, as a Stable-Baselines3 plug-in
docs_dir: docs
site_dir: site
strict: true
validation:
  omitted_files: warn  # a page missing from the nav fails the strict build
  links:
    anchors: warn  # so does a link to a missing heading

exclude_docs: |
  hooks/

watch:
  - sb3_rank2reward
  - docs/hooks

theme:
  name: material
  font: false  # no Google Fonts: the site builds and reads offline
  features:
    - navigation.sections
    - navigation.indexes
    - navigation.top
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      toggle:
        icon: material/brightness-7
        name: dark mode
    - scheme: slate
      toggle:
        icon: material/brightness-4
        name: light mode

hooks:
  - docs/hooks/api_reference.py
  - docs/hooks/cli_reference.py

plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: sphinx
            extensions:
              - docs/hooks/griffe_sphinx.py:SphinxRoles
            show_root_heading: true
            show_root_full_path: true
            heading_level: 1
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
            show_signature_annotations: true
            separate_signature: true
            signature_crossrefs: true
            show_source: true
            show_symbol_type_heading: true
            show_symbol_type_toc: true
            summary: true

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.snippets:
      base_path: ["."]  # docs/changelog.md includes CHANGELOG.md from the repository root
      check_paths: true
  - pymdownx.superfences:
      custom_fences:
        - name: mermaid
          class: mermaid
          format: !!python/name:pymdownx.superfences.fence_code_format

extra_javascript:  # loaded by the browser when a page is read; nothing is downloaded at build time
  - https://unpkg.com/mathjax@3/es5/tex-mml-chtml.js

nav:
  - Home: index.md
  - The method: method.md
  - User guide: guide.md
  - From videos to a ranker: video.md
  - Training an agent: training.md
  - Your own videos and environment: own-data.md
  - Troubleshooting: troubleshooting.md
  - Scaling up: scaling.md
  - "Two-wall maze: the reward landscape": maze.md
  - rl-zoo3: zoo.md
  - CLI reference: cli.md
  - FAQ: faq.md
  - Deviations from the paper: deviations.md
  - Benchmarks: benchmarks.md
  - "Findings: the runs behind the benchmarks": findings.md
  - Architecture: architecture.md
  - Changelog and stability: changelog.md
  - API reference: api/index.md
