-- mc_current_pi: d and q current PI with the voltage-circle limit and
-- conditional-integration anti-windup (docs/algorithms.md, current loop).
--
-- Bit-true twin of firmware_model/fpga/mc_current_pi.py (class
-- mc_current_pi), which documents the arithmetic, the circle algorithm and
-- the error bounds; the benches prove the two equal
-- (cocotb_tests/test_mc_current_pi.py).  Per axis x in {d, q}:
--
--   e_x = i_x_ref - i_x;  p_x = cur_kp e_x;  inc_x = cur_ki_ts e_x     (exact)
--   t_x = p_x + s_x + inc_x                                             (exact)
--   over = |round(t)| > v_limit                                         (circle test)
--   s_x <= s_x if over and sgn(inc_x) = sgn(t_x), else s_x + inc_x      (SAT, never acts)
--   u_x = p_x + s_x;  v = u rounded to v_dq, or u scaled onto the circle if over
--
-- Circle test and limit on w = u (or t) rounded HALF_UP to mc_fmt_v_pi_sum_c
-- (F fractional bits), with a_x = |w_x|:
--   k = max(0, bitlen(max(a_d, a_q)) - (F+1));  b_x = a_x >> k
--   N = b_d**2 + b_q**2;  over = k > 0 or N > (v_limit 2**(F-F_vl))**2
--   r = isqrt(N - 1) + 1 (= ceil(sqrt(N)); restoring isqrt, 2 bits per clock)
--   v_x = sgn(w_x) floor(b_x v_limit 2**(F_out-F_vl) / r) (restoring division, 1 bit per clock)
--
-- Axes (generic axes_g): one integrator bank per axis, s_d_r / s_q_r flat
-- (axis a in bits (a+1)S-1 downto aS, for a VPI reader), the axis code
-- sampled with in_valid (an axis >= axes_g is ignored); with axes_g = 1 the
-- axis port may be left open.
--
-- Scaling and overflow: every product and sum before w is exact; w's SAT
-- and the integrator's SAT never act for the spec's formats (the model
-- checks the first from the formats; the second is proved in its docstring
-- and tested).
--
-- Timing (the contract of firmware_model/fpga/_block.py): a sequential state
-- machine with one multiplier for all its products (below).  The input
-- cycle captures the errors, then: products (4 clocks), trial sum,
-- normalise, squares/test (2), integrator update, normalise, squares (2),
-- isqrt (sqrt_iters_c clocks; the two dividends on the multiplier meanwhile),
-- division (div_iters_c clocks), output: out_valid latency_c = 14 +
-- sqrt_iters_c + div_iters_c cycles after the input (61 for the paper's
-- spec), whatever the data.  II = latency_c: in_valid is
-- ignored while busy (once per PWM period is thousands of clocks apart).
-- Outputs hold while out_valid = '0'.

library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;

library work;
use work.mc_fix_pkg.all;
use work.mc_params_pkg.all;
use work.mc_axes_pkg.all;

entity mc_current_pi is
  generic (
    axes_g : positive := 1   -- axes sharing this instance: one integrator bank each
  );
  port (
    clk       : in  std_logic;
    rst       : in  std_logic;   -- synchronous, active high: integrators to zero
    in_valid  : in  std_logic;
    axis      : in  std_logic_vector(mc_axis_width(axes_g) - 1 downto 0) := (others => '0');
    i_d_ref   : in  std_logic_vector(mc_fix_width(mc_fmt_i_dq_c) - 1 downto 0);
    i_q_ref   : in  std_logic_vector(mc_fix_width(mc_fmt_i_dq_c) - 1 downto 0);
    i_d       : in  std_logic_vector(mc_fix_width(mc_fmt_i_dq_c) - 1 downto 0);
    i_q       : in  std_logic_vector(mc_fix_width(mc_fmt_i_dq_c) - 1 downto 0);
    out_valid : out std_logic;
    v_d       : out std_logic_vector(mc_fix_width(mc_fmt_v_dq_c) - 1 downto 0);
    v_q       : out std_logic_vector(mc_fix_width(mc_fmt_v_dq_c) - 1 downto 0)
  );
end entity mc_current_pi;

architecture rtl of mc_current_pi is
  constant i_fmt_c   : mc_fix_fmt_t := mc_fmt_i_dq_c;
  constant e_fmt_c   : mc_fix_fmt_t := mc_fmt_i_err_c;
  constant s_fmt_c   : mc_fix_fmt_t := mc_fmt_v_pi_int_c;
  constant w_fmt_c   : mc_fix_fmt_t := mc_fmt_v_pi_sum_c;
  constant v_fmt_c   : mc_fix_fmt_t := mc_fmt_v_dq_c;
  constant kp_fmt_c  : mc_fix_fmt_t := mc_cur_kp_fmt_c;
  constant ki_fmt_c  : mc_fix_fmt_t := mc_cur_ki_ts_fmt_c;
  constant vl_fmt_c  : mc_fix_fmt_t := mc_v_limit_fmt_c;
  constant p_fmt_c   : mc_fix_fmt_t := mc_fix_mult_fmt(kp_fmt_c, e_fmt_c);
  constant inc_fmt_c : mc_fix_fmt_t := mc_fix_mult_fmt(ki_fmt_c, e_fmt_c);
  constant ps_fmt_c  : mc_fix_fmt_t := mc_fix_add_fmt(p_fmt_c, s_fmt_c);
  constant t_fmt_c   : mc_fix_fmt_t := mc_fix_add_fmt(ps_fmt_c, inc_fmt_c);

  constant ww_c          : natural := mc_fix_width(w_fmt_c);
  constant b_bits_c      : natural := w_fmt_c.f + 1;              -- b_x < 2**(F+1)
  constant n_bits_c      : natural := 2 * b_bits_c + 1;           -- N < 2**(2F+3)
  constant sqrt_iters_c  : natural := (n_bits_c + 1) / 2;
  constant r_bits_c      : natural := sqrt_iters_c + 1;           -- r <= 2**sqrt_iters
  constant q_shift_c     : natural := v_fmt_c.f - vl_fmt_c.f;
  constant div_iters_c   : natural := mc_fix_width(vl_fmt_c) + q_shift_c;  -- quotient bits
  constant d_bits_c      : natural := b_bits_c + div_iters_c;     -- dividend b * scale
  constant latency_c     : natural := 14 + sqrt_iters_c + div_iters_c;
  constant sw_c          : natural := mc_fix_width(s_fmt_c);
  -- the one multiplier: signed operands wide enough for every product it forms
  constant ma_bits_c     : natural := maximum(maximum(mc_fix_width(kp_fmt_c) + 1 - kp_fmt_c.s,
                                                    mc_fix_width(ki_fmt_c) + 1 - ki_fmt_c.s), b_bits_c + 1);
  constant mb_bits_c     : natural := maximum(maximum(mc_fix_width(e_fmt_c) + 1 - e_fmt_c.s, b_bits_c + 1),
                                            div_iters_c + 1);

  subtype e_word_t   is std_logic_vector(mc_fix_width(e_fmt_c) - 1 downto 0);
  subtype p_word_t   is std_logic_vector(mc_fix_width(p_fmt_c) - 1 downto 0);
  subtype inc_word_t is std_logic_vector(mc_fix_width(inc_fmt_c) - 1 downto 0);
  subtype s_word_t   is std_logic_vector(mc_fix_width(s_fmt_c) - 1 downto 0);
  subtype ps_word_t  is std_logic_vector(mc_fix_width(ps_fmt_c) - 1 downto 0);
  subtype t_word_t   is std_logic_vector(mc_fix_width(t_fmt_c) - 1 downto 0);
  subtype w_word_t   is std_logic_vector(ww_c - 1 downto 0);
  subtype v_word_t   is std_logic_vector(mc_fix_width(v_fmt_c) - 1 downto 0);

  -- (v_limit 2**(F - F_vl))**2, the squared radius in N's units
  function vl2 return unsigned is
    constant vl_c : unsigned(b_bits_c - 1 downto 0) :=
      shift_left(resize(unsigned(mc_v_limit_c), b_bits_c), w_fmt_c.f - vl_fmt_c.f);
  begin
    return resize(vl_c * vl_c, n_bits_c);
  end function;
  constant vl2_c   : unsigned(n_bits_c - 1 downto 0) := vl2;
  -- v_limit 2**(F_out - F_vl): the numerator scale of the division
  constant scale_c : unsigned(div_iters_c - 1 downto 0) :=
    shift_left(resize(unsigned(mc_v_limit_c), div_iters_c), q_shift_c);

  function sgn(x : std_logic_vector) return integer is
  begin
    if signed(x) > 0 then
      return 1;
    elsif signed(x) < 0 then
      return -1;
    end if;
    return 0;
  end function;

  -- integrator of axis a in a bank (constant slices: a mux)
  function bank(v : std_logic_vector; a : natural) return s_word_t is
    variable r : s_word_t := (others => '0');
  begin
    for j in 0 to axes_g - 1 loop
      if j = a then
        r := v((j + 1) * sw_c - 1 downto j * sw_c);
      end if;
    end loop;
    return r;
  end function;

  function mag(w : w_word_t) return unsigned is
    variable a_v : signed(ww_c downto 0);
  begin
    a_v := abs(resize(signed(w), ww_c + 1));
    return unsigned(a_v(ww_c - 1 downto 0));
  end function;

  type state_t is (st_idle, st_prod, st_trial, st_norm, st_square, st_update, st_isqrt, st_div, st_out);
  signal state_r : state_t := st_idle;
  signal pass_r  : std_logic := '0';   -- '0': test of the trial sum t, '1': limit of u

  signal e_d_r, e_q_r       : e_word_t;
  signal p_d_r, p_q_r       : p_word_t;
  signal inc_d_r, inc_q_r   : inc_word_t;
  signal t_sgn_d_r, t_sgn_q_r : integer range -1 to 1 := 0;
  signal s_d_r, s_q_r       : std_logic_vector(axes_g * sw_c - 1 downto 0) := (others => '0');  -- banks
  signal ax_r               : natural range 0 to axes_g - 1 := 0;   -- the axis of the step
  signal sd_r, sq_r         : s_word_t;                         -- its integrators
  signal w_d_r, w_q_r       : w_word_t;
  signal vu_d_r, vu_q_r     : v_word_t;                         -- u rounded (unlimited output)
  signal big_r, over_r      : std_logic := '0';
  signal b_d_r, b_q_r       : unsigned(b_bits_c - 1 downto 0);
  signal n_r                : unsigned(n_bits_c - 1 downto 0);
  signal x_r                : unsigned(2 * sqrt_iters_c - 1 downto 0);   -- radicand, shifted left
  signal rem_r, root_r      : unsigned(r_bits_c + 1 downto 0);
  signal rd_d_r, rd_q_r     : unsigned(d_bits_c - 1 downto 0);           -- division remainders
  signal dv_r               : unsigned(r_bits_c + div_iters_c - 1 downto 0);  -- r << i
  signal q_d_r, q_q_r       : unsigned(div_iters_c - 1 downto 0);
  signal count_r            : natural range 0 to sqrt_iters_c + div_iters_c := 0;
  signal ph_r               : natural range 0 to 3 := 0;   -- product step within st_prod / st_square
  signal ma                 : signed(ma_bits_c - 1 downto 0);
  signal mb                 : signed(mb_bits_c - 1 downto 0);
  signal mp                 : signed(ma_bits_c + mb_bits_c - 1 downto 0);
  signal vd_r, vq_r         : v_word_t := (others => '0');
  signal valid_r            : std_logic := '0';

  -- a code as a signed multiplier operand of n bits (unsigned codes zero-extended)
  function op(x : std_logic_vector; fmt : mc_fix_fmt_t; n : natural) return signed is
  begin
    if fmt.s = 1 then
      return resize(signed(x), n);
    end if;
    return signed(resize(unsigned(x), n));
  end function;

begin

  -- The one multiplier of the block, time-shared by every product of a step
  -- (kp e_d, kp e_q, ki e_d, ki e_q; b_d**2, b_q**2 in both passes; the
  -- dividends b_d scale, b_q scale during the isqrt, which needs none): its
  -- operands selected by the state, its product taken by the state into its
  -- register.  One product per clock; nothing else in this entity multiplies.
  ma <= op(mc_cur_kp_c, kp_fmt_c, ma_bits_c)    when state_r = st_prod and ph_r < 2 else
        op(mc_cur_ki_ts_c, ki_fmt_c, ma_bits_c) when state_r = st_prod else
        signed(resize(b_q_r, ma_bits_c))        when (state_r = st_square and ph_r = 1)
                                                     or (state_r = st_isqrt and count_r = 1) else
        signed(resize(b_d_r, ma_bits_c));
  mb <= op(e_q_r, e_fmt_c, mb_bits_c)           when state_r = st_prod and (ph_r = 1 or ph_r = 3) else
        op(e_d_r, e_fmt_c, mb_bits_c)           when state_r = st_prod else
        signed(resize(scale_c, mb_bits_c))      when state_r = st_isqrt else
        signed(resize(b_q_r, mb_bits_c))        when state_r = st_square and ph_r = 1 else
        signed(resize(b_d_r, mb_bits_c));
  mp <= ma * mb;

  assert s_fmt_c.f = inc_fmt_c.f and s_fmt_c.s = 1 and w_fmt_c.f <= t_fmt_c.f
         and vl_fmt_c.s = 0 and vl_fmt_c.i <= 1 and vl_fmt_c.f <= w_fmt_c.f and q_shift_c >= 0
         and n_bits_c <= 62 and d_bits_c <= 62 and sqrt_iters_c >= 2
    report "mc_current_pi: formats outside what the model accepts (see mc_current_pi.py)" severity failure;

  p_reg : process (clk)
    variable ps_v             : ps_word_t;
    variable t_d_v, t_q_v     : t_word_t;
    variable a_d_v, a_q_v, m_v : unsigned(ww_c - 1 downto 0);
    variable k_v              : natural range 0 to ww_c;
    variable n_v              : unsigned(n_bits_c - 1 downto 0);
    variable s_v              : s_word_t;
    variable u_d_v, u_q_v     : ps_word_t;
    variable rem_v, trial_v   : unsigned(r_bits_c + 1 downto 0);
    variable r_v              : unsigned(r_bits_c - 1 downto 0);
  begin
    if rising_edge(clk) then
      valid_r <= '0';
      case state_r is
        when st_idle =>
          if in_valid = '1' and unsigned(axis) < axes_g then
            ax_r    <= to_integer(unsigned(axis));
            e_d_r   <= mc_fix_sub(i_d_ref, i_fmt_c, i_d, i_fmt_c, e_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
            e_q_r   <= mc_fix_sub(i_q_ref, i_fmt_c, i_q, i_fmt_c, e_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
            state_r <= st_prod;
          end if;

        when st_prod =>   -- exact products, one per clock (codes: the formats are the exact ones)
          sd_r <= bank(s_d_r, ax_r);   -- the axis' integrators
          sq_r <= bank(s_q_r, ax_r);
          case ph_r is
            when 0 => p_d_r   <= std_logic_vector(resize(mp, p_word_t'length));
            when 1 => p_q_r   <= std_logic_vector(resize(mp, p_word_t'length));
            when 2 => inc_d_r <= std_logic_vector(resize(mp, inc_word_t'length));
            when others => inc_q_r <= std_logic_vector(resize(mp, inc_word_t'length));
          end case;
          if ph_r = 3 then
            ph_r    <= 0;
            state_r <= st_trial;
          else
            ph_r <= ph_r + 1;
          end if;

        when st_trial =>  -- exact trial sums t = p + s + inc, rounded to the working format
          ps_v  := mc_fix_add(p_d_r, p_fmt_c, sd_r, s_fmt_c, ps_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
          t_d_v := mc_fix_add(ps_v, ps_fmt_c, inc_d_r, inc_fmt_c, t_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
          ps_v  := mc_fix_add(p_q_r, p_fmt_c, sq_r, s_fmt_c, ps_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
          t_q_v := mc_fix_add(ps_v, ps_fmt_c, inc_q_r, inc_fmt_c, t_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
          t_sgn_d_r <= sgn(t_d_v);
          t_sgn_q_r <= sgn(t_q_v);
          w_d_r   <= mc_fix_resize(t_d_v, t_fmt_c, w_fmt_c, mc_fix_rnd_half_up, mc_fix_ovf_sat);
          w_q_r   <= mc_fix_resize(t_q_v, t_fmt_c, w_fmt_c, mc_fix_rnd_half_up, mc_fix_ovf_sat);
          pass_r  <= '0';
          state_r <= st_norm;

        when st_norm =>   -- normalisation shift k, b = |w| >> k
          a_d_v := mag(w_d_r);
          a_q_v := mag(w_q_r);
          m_v   := a_d_v when a_d_v > a_q_v else a_q_v;
          k_v   := 0;   -- bitlen(m) - (F + 1), at least 0
          for j in ww_c - 1 downto b_bits_c loop
            if m_v(j) = '1' then
              k_v := j + 1 - b_bits_c;
              exit;
            end if;
          end loop;
          b_d_r   <= resize(shift_right(a_d_v, k_v), b_bits_c);
          b_q_r   <= resize(shift_right(a_q_v, k_v), b_bits_c);
          big_r   <= '1' when k_v > 0 else '0';
          state_r <= st_square;

        when st_square => -- N = b_d**2 + b_q**2 over two clocks, then the circle test
          if ph_r = 0 then
            n_r  <= resize(unsigned(mp), n_bits_c);   -- b_d**2
            ph_r <= 1;
          else
            n_v    := n_r + resize(unsigned(mp), n_bits_c);
            n_r    <= n_v;
            over_r <= '1' when big_r = '1' or n_v > vl2_c else '0';
            if n_v = 0 then
              x_r <= (others => '0');
            else
              x_r <= resize(n_v - 1, x_r'length);
            end if;
            rem_r   <= (others => '0');
            root_r  <= (others => '0');
            count_r <= 0;
            ph_r    <= 0;
            state_r <= st_isqrt when pass_r = '1' else st_update;
          end if;

        when st_update => -- conditional integration on the trial test, then u = p + s
          s_v := mc_fix_add(sd_r, s_fmt_c, inc_d_r, inc_fmt_c, s_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_sat);
          if over_r = '1' and sgn(inc_d_r) = t_sgn_d_r then
            s_v := sd_r;
          end if;
          for j in 0 to axes_g - 1 loop
            if j = ax_r then
              s_d_r((j + 1) * sw_c - 1 downto j * sw_c) <= s_v;
            end if;
          end loop;
          u_d_v := mc_fix_add(p_d_r, p_fmt_c, s_v, s_fmt_c, ps_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
          s_v := mc_fix_add(sq_r, s_fmt_c, inc_q_r, inc_fmt_c, s_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_sat);
          if over_r = '1' and sgn(inc_q_r) = t_sgn_q_r then
            s_v := sq_r;
          end if;
          for j in 0 to axes_g - 1 loop
            if j = ax_r then
              s_q_r((j + 1) * sw_c - 1 downto j * sw_c) <= s_v;
            end if;
          end loop;
          u_q_v := mc_fix_add(p_q_r, p_fmt_c, s_v, s_fmt_c, ps_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
          w_d_r   <= mc_fix_resize(u_d_v, ps_fmt_c, w_fmt_c, mc_fix_rnd_half_up, mc_fix_ovf_sat);
          w_q_r   <= mc_fix_resize(u_q_v, ps_fmt_c, w_fmt_c, mc_fix_rnd_half_up, mc_fix_ovf_sat);
          vu_d_r  <= mc_fix_resize(u_d_v, ps_fmt_c, v_fmt_c, mc_fix_rnd_half_up, mc_fix_ovf_sat);
          vu_q_r  <= mc_fix_resize(u_q_v, ps_fmt_c, v_fmt_c, mc_fix_rnd_half_up, mc_fix_ovf_sat);
          pass_r  <= '1';
          state_r <= st_norm;

        when st_isqrt =>  -- restoring isqrt of N - 1, two radicand bits per clock
          -- (the root and the quotients are used only when the output is limited: the
          -- datapath is enabled by over_r, the count and the timing are not -- the same
          -- outputs and latency, and half the simulated work)
          if over_r = '1' then
            -- the dividends of the division, meanwhile on the multiplier
            if count_r = 0 then
              rd_d_r <= resize(unsigned(mp), d_bits_c);   -- b_d scale
            elsif count_r = 1 then
              rd_q_r <= resize(unsigned(mp), d_bits_c);   -- b_q scale
            end if;
            rem_v   := shift_left(rem_r, 2) or resize(x_r(x_r'high downto x_r'high - 1), rem_v'length);
            trial_v := shift_left(root_r, 2) or to_unsigned(1, trial_v'length);
            x_r     <= shift_left(x_r, 2);
            if rem_v >= trial_v then
              rem_r  <= rem_v - trial_v;
              root_r <= shift_left(root_r, 1) or to_unsigned(1, root_r'length);
            else
              rem_r  <= rem_v;
              root_r <= shift_left(root_r, 1);
            end if;
          end if;
          if count_r = sqrt_iters_c - 1 then
            count_r <= 0;
            state_r <= st_div;
          else
            count_r <= count_r + 1;
          end if;

        when st_div =>    -- restoring division b * scale / r, one quotient bit per clock
          if over_r = '0' then
            null;           -- unused quotients (see st_isqrt)
          elsif count_r = 0 then
            -- r = ceil(sqrt(N)) = isqrt(N - 1) + 1 (1 for N = 0, where b = 0)
            if n_r = 0 then
              r_v := to_unsigned(1, r_bits_c);
            else
              r_v := resize(root_r, r_bits_c) + 1;
            end if;
            dv_r <= shift_left(resize(r_v, dv_r'length), div_iters_c - 2);
            if rd_d_r >= shift_left(resize(r_v, d_bits_c + 1), div_iters_c - 1) then
              rd_d_r <= rd_d_r - resize(shift_left(resize(r_v, d_bits_c + 1), div_iters_c - 1), d_bits_c);
              q_d_r  <= to_unsigned(1, div_iters_c);
            else
              q_d_r  <= to_unsigned(0, div_iters_c);
            end if;
            if rd_q_r >= shift_left(resize(r_v, d_bits_c + 1), div_iters_c - 1) then
              rd_q_r <= rd_q_r - resize(shift_left(resize(r_v, d_bits_c + 1), div_iters_c - 1), d_bits_c);
              q_q_r  <= to_unsigned(1, div_iters_c);
            else
              q_q_r  <= to_unsigned(0, div_iters_c);
            end if;
          else
            dv_r <= shift_right(dv_r, 1);
            if resize(rd_d_r, dv_r'length) >= dv_r then
              rd_d_r <= rd_d_r - resize(dv_r, d_bits_c);
              q_d_r  <= shift_left(q_d_r, 1) or to_unsigned(1, div_iters_c);
            else
              q_d_r  <= shift_left(q_d_r, 1);
            end if;
            if resize(rd_q_r, dv_r'length) >= dv_r then
              rd_q_r <= rd_q_r - resize(dv_r, d_bits_c);
              q_q_r  <= shift_left(q_q_r, 1) or to_unsigned(1, div_iters_c);
            else
              q_q_r  <= shift_left(q_q_r, 1);
            end if;
          end if;
          if count_r = div_iters_c - 1 then
            state_r <= st_out;
          else
            count_r <= count_r + 1;
          end if;

        when st_out =>    -- the realised output
          if over_r = '1' then
            if signed(w_d_r) < 0 then
              vd_r <= std_logic_vector(-resize(signed('0' & q_d_r), v_word_t'length));
            else
              vd_r <= std_logic_vector(resize(signed('0' & q_d_r), v_word_t'length));
            end if;
            if signed(w_q_r) < 0 then
              vq_r <= std_logic_vector(-resize(signed('0' & q_q_r), v_word_t'length));
            else
              vq_r <= std_logic_vector(resize(signed('0' & q_q_r), v_word_t'length));
            end if;
          else
            vd_r <= vu_d_r;
            vq_r <= vu_q_r;
          end if;
          valid_r <= '1';
          state_r <= st_idle;
      end case;
      if rst = '1' then
        state_r <= st_idle;
        ph_r    <= 0;
        s_d_r   <= (others => '0');
        s_q_r   <= (others => '0');
        valid_r <= '0';
      end if;
    end if;
  end process p_reg;

  out_valid <= valid_r;
  v_d       <= vd_r;
  v_q       <= vq_r;

end architecture rtl;
