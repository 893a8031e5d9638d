# The notebooks as a website: `./dev site` (tools/site.py) builds it into site/.
# tools/site.py stages the pages first (docs_site/, README.md as readme.md with its pictures,
# the executed notebooks/*.ipynb) and sets `docs_dir` and the navigation; nothing is executed.
site_name: fitkoch
site_description: The modified Koch curve model of hanging cloth, in JAX, with notebooks
docs_dir: docs_site
use_directory_urls: false       # plain .html files: pages and links also work opened from disk
theme:
  name: material
  font: false                   # no web fonts: the site loads nothing from the network
  features:
    - navigation.footer         # previous / next links at the foot of every page
    - navigation.sections
plugins:
  - search
  - mkdocs-jupyter:
      include: ["*.ipynb"]
      execute: false            # the notebooks' kept outputs, as executed and checked by nbval
      include_requirejs: false
      cache: false
markdown_extensions:
  - tables
  - toc:
      permalink: true
