site_name: vsenvs
site_description: Gymnasium environments for active perception and visual servoing, with analytic observers and baselines
docs_dir: docs
strict: true
# Every link and every #anchor between pages must resolve; a broken one is a warning, which strict mode fails on.
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
theme:
  name: material
  font: false  # no web fonts: the site builds and reads offline
  features:
    - navigation.sections
    - toc.follow
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              # "x, y: ..." documents two parameters in one entry: griffe would read one unknown name.
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            members_order: source
            heading_level: 2
            merge_init_into_class: true
            show_signature_annotations: true
            separate_signature: false
markdown_extensions:
  - attr_list
  - admonition
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.details
nav:
  - Home: index.md
  - Conventions: conventions.md
  - Maths: maths.md
  - Environments: environments.md
  - Baselines: baselines.md
  - Learned perception: learned-perception.md
  - Command line: cli.md
  - Suite benchmark: benchmark.md
  - Results: results.md
  - Speed: speed.md
  - Reliability: reliability.md
  - Input policy: input-policy.md
  - Renderers: renderer.md
  - First use: first-use.md
  - Contributing: contributing.md
  - API:
      - api/index.md
      - vsenvs: api/vsenvs.md
      - vsenvs.registry: api/registry.md
      - vsenvs.geometry: api/geometry.md
      - vsenvs.camera: api/camera.md
      - vsenvs.features: api/features.md
      - vsenvs.estimators: api/estimators.md
      - vsenvs.envs: api/envs.md
      - vsenvs.vector: api/vector.md
      - baselines: api/baselines.md
