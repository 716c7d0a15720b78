-- mc_pwm: centre-aligned PWM generator, complementary gates with dead time,
-- ADC sampling strobe.
--
-- Cycle-accurate twin of firmware_model/fpga/mc_pwm.py (class mc_pwm), which
-- documents the behaviour; cocotb_tests/test_mc_pwm.py compares every cycle.
--
--   cnt: 0, 1, .., P, P-1, .., 1, 0, .. (period 2P clocks, P = period_g)
--   compares loaded from cmp_a/b/c at the edge where cnt becomes 0
--   r_x = cnt < act_x counting up (cnt 0..P-1), cnt <= act_x counting down
--   (cnt P..1): on for exactly 2 min(act_x, P) clocks, duty act_x / P
--   x_hi = r_x and (clocks since r_x changed, saturated) >= dead_g
--   x_lo = not r_x and (the same) >= dead_g   (never both on)
--   adc_sample = '1' in the clock with cnt = 0
--
-- Synchronous active-high rst: cnt = 0 counting up, compares 0, gates off.

library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;

library work;
use work.mc_fix_pkg.all;
use work.mc_params_pkg.all;

entity mc_pwm is
  generic (
    period_g : positive := to_integer(unsigned(mc_pwm_period_c));
    dead_g   : natural  := to_integer(unsigned(mc_dead_time_c))
  );
  port (
    clk        : in  std_logic;
    rst        : in  std_logic;   -- synchronous, active high
    cmp_a      : in  std_logic_vector(mc_fix_width(mc_fmt_pwm_compare_c) - 1 downto 0);
    cmp_b      : in  std_logic_vector(mc_fix_width(mc_fmt_pwm_compare_c) - 1 downto 0);
    cmp_c      : in  std_logic_vector(mc_fix_width(mc_fmt_pwm_compare_c) - 1 downto 0);
    cnt        : out std_logic_vector(mc_fix_width(mc_fmt_pwm_compare_c) - 1 downto 0);
    adc_sample : out std_logic;
    a_hi       : out std_logic;
    a_lo       : out std_logic;
    b_hi       : out std_logic;
    b_lo       : out std_logic;
    c_hi       : out std_logic;
    c_lo       : out std_logic
  );
end entity mc_pwm;

architecture rtl of mc_pwm is
  constant w_c : natural := mc_fix_width(mc_fmt_pwm_compare_c);
  subtype cnt_t is unsigned(w_c - 1 downto 0);
  type cmp_arr_t is array (0 to 2) of cnt_t;
  subtype run_t is natural range 0 to dead_g;
  type run_arr_t is array (0 to 2) of run_t;

  signal cnt_r   : cnt_t := (others => '0');
  signal up_r    : std_logic := '1';
  signal first_r : std_logic := '1';
  signal act_r   : cmp_arr_t := (others => (others => '0'));
  signal rp_r    : std_logic_vector(0 to 2) := (others => '0');
  signal run_r   : run_arr_t := (others => 0);
  signal hi_r    : std_logic_vector(0 to 2) := (others => '0');
  signal lo_r    : std_logic_vector(0 to 2) := (others => '0');
  signal adc_r   : std_logic := '0';
begin

  p_reg : process (clk)
    variable r     : std_logic;
    variable run_v : run_t;
    variable nxt   : cnt_t;
    variable cmp_v : cmp_arr_t;
  begin
    if rising_edge(clk) then
      cmp_v := (unsigned(cmp_a), unsigned(cmp_b), unsigned(cmp_c));
      -- raw leg states and dead time, from the pre-edge counter and compares
      for x in 0 to 2 loop
        if (up_r = '1' and cnt_r < act_r(x)) or (up_r = '0' and cnt_r <= act_r(x)) then
          r := '1';
        else
          r := '0';
        end if;
        if first_r = '1' or r /= rp_r(x) then
          run_v := 0;
        elsif run_r(x) < dead_g then
          run_v := run_r(x) + 1;
        else
          run_v := dead_g;
        end if;
        rp_r(x)  <= r;
        run_r(x) <= run_v;
        if run_v >= dead_g then
          hi_r(x) <= r;
          lo_r(x) <= not r;
        else
          hi_r(x) <= '0';
          lo_r(x) <= '0';
        end if;
      end loop;
      first_r <= '0';
      -- the up/down counter
      if up_r = '1' then
        nxt := cnt_r + 1;
        if nxt = period_g then
          up_r <= '0';
        end if;
      else
        nxt := cnt_r - 1;
        if nxt = 0 then
          up_r <= '1';
        end if;
      end if;
      cnt_r <= nxt;
      -- shadow load at the turning point to 0, and the ADC strobe
      if nxt = 0 then
        act_r <= cmp_v;
        adc_r <= '1';
      else
        adc_r <= '0';
      end if;
      if rst = '1' then
        cnt_r   <= (others => '0');
        up_r    <= '1';
        first_r <= '1';
        act_r   <= (others => (others => '0'));
        rp_r    <= (others => '0');
        run_r   <= (others => 0);
        hi_r    <= (others => '0');
        lo_r    <= (others => '0');
        adc_r   <= '0';
      end if;
    end if;
  end process p_reg;

  cnt        <= std_logic_vector(cnt_r);
  adc_sample <= adc_r;
  a_hi       <= hi_r(0);
  a_lo       <= lo_r(0);
  b_hi       <= hi_r(1);
  b_lo       <= lo_r(1);
  c_hi       <= hi_r(2);
  c_lo       <= lo_r(2);

end architecture rtl;
