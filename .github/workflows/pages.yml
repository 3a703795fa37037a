# Build the web companion and publish it with GitHub Pages.
# The demo catalog runs offline (phantom crops), so the build needs no data access; the site is
# uploaded as the Pages artifact and deployed by the official actions.
name: pages

on:
  push:
    branches: [main]
  workflow_dispatch:

# Deploying to Pages needs these two, and reading the repository needs contents: read.
permissions:
  contents: read
  pages: write
  id-token: write

# One deployment at a time; a newer push supersedes a queued one but never cancels a running deploy.
concurrency:
  group: pages
  cancel-in-progress: false

jobs:
  build:
    runs-on: ubuntu-latest
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
          cache: pip
      - id: pages
        uses: actions/configure-pages@v5
      - name: Install sitegen
        # Editable, as the quick start installs it: sitegen reads its pages, templates and paper
        # folder from the checkout it was installed from.
        run: python -m pip install -e .
      - name: Build the site
        env:
          # Absolute URL of the published site: Neuroglancer links fetch the site's meshes from it.
          SITEGEN_SITE_URL: ${{ steps.pages.outputs.base_url }}/
        # --strict: a build that warned (a page's unknown front-matter key, a crop's annotation)
        # fails here rather than being published.
        run: sitegen build --strict
      - uses: actions/upload-pages-artifact@v3
        with:
          path: site

  deploy:
    needs: build
    runs-on: ubuntu-latest
    environment:
      name: github-pages
      url: ${{ steps.deployment.outputs.page_url }}
    steps:
      - id: deployment
        uses: actions/deploy-pages@v4
