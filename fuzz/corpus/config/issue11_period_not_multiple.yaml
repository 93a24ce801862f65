loop: {base_period_ms: 2}
controllers: {lqi: {period_ms: 3}}
